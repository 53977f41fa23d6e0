"""Runs sent to a Dask cluster, and sent again when the cluster loses them (docs/sweeps.md):
the sweep's and the search's shared way of submitting ``run_task``.

A worker that dies takes with it what it held.  Its queued runs go to another worker, but
the ship's files, scattered once to every worker, can be lost with it: Dask then cancels the
runs waiting for them ("lost dependencies", "already forgotten").  Such a run is sent again,
with the files scattered again under a new key, up to :data:`RESUBMITS` times."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

#: how many times a run the cluster lost is sent again before it counts as failed
RESUBMITS = 3
#: the longest a wait for a run goes without looking for a first SIGINT or SIGTERM [s]
POLL = 0.1


class Submitter:
    """Submits ``task(run, spec, files, *extra)`` with the ship's files (``blobs``: bytes by
    SHA-256) scattered once to every worker, and again when they were lost; ``futs`` maps each
    future in flight to its key (what the caller gets back with it)."""

    def __init__(self, client: Any, blobs: dict[str, bytes], task: Callable[..., Any],
                 *extra: Any) -> None:
        self.client, self.blobs, self.task, self.extra = client, blobs, task, extra
        self.remote: dict[str, Any] = {}
        self.futs: dict[Any, Any] = {}
        self.sent: dict[Any, int] = {}

    def submit(self, key: Any, run: Any, spec: Any) -> Any:
        """Send ``run`` (its ship ``spec``); the future is also kept in ``futs`` under ``key``."""
        for h in spec.blobs:
            if h not in self.remote:
                self.remote[h] = self.client.scatter(self.blobs[h], broadcast=True)
            elif self.remote[h].status != "finished":  # lost: again, under a new key
                self.remote[h] = self.client.scatter(self.blobs[h], broadcast=True,
                                                     hash=False)
        f = self.client.submit(self.task, run, spec, {h: self.remote[h] for h in spec.blobs},
                               *self.extra, pure=False)
        self.futs[f] = key
        return f

    def outcome(self, f: Any, name: Any) -> dict[str, Any] | str | None:
        """The result of ``f`` (its run named ``name``); ``None``: lost by the cluster, to be
        sent again; a string: why the run failed for good (lost every time, or it killed the
        workers it ran on, Dask's ``KilledWorker``)."""
        from concurrent.futures import CancelledError

        from distributed import KilledWorker

        try:
            return dict(f.result())
        except CancelledError as e:
            self.sent[name] = self.sent.get(name, 0) + 1
            if self.sent[name] <= RESUBMITS:
                return None
            return f"lost by the cluster {self.sent[name]} times ({e})"
        except KilledWorker as e:
            return f"KilledWorker: {e}"


def next_done(ac: Any, futs: dict[Any, Any]) -> Any:
    """The next finished future of ``ac`` (a Dask ``as_completed`` over the futures ``futs``
    in flight), ``None`` when none is left.  While it waits, a first SIGINT or SIGTERM is acted
    on within :data:`POLL` seconds (:func:`cosim.interrupt.check`), not only once a run comes
    back: a run that never ends (a plug-in whose call never returns, on a worker) would
    otherwise hold a sweep or a search for ever (docs/sweeps.md)."""
    from concurrent.futures import CancelledError

    from dask.distributed import wait

    from cosim.interrupt import check

    while not ac.has_ready():
        check()
        if ac.is_empty():
            return None
        try:
            wait(list(futs), timeout=POLL, return_when="FIRST_COMPLETED")
        except TimeoutError:
            pass
        except CancelledError:  # a run the cluster lost: as_completed hands it over next
            time.sleep(0.001)
    return next(ac)
