"""The loop of ``shipcosim search`` and what it writes (docs/search.md): batches of a method's
candidates on the Dask cluster, each result into the study's database as it arrives; then
``search.parquet``, the worst runs as a suite (``worst.csv``, ``worst.targets.csv``) and their
folders with figures and ``report.html``, ``search.json`` and ``progress.png``."""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from cosim.files import atomic_write, hold_dir, unlock_dir, writable_dir
from scenarios import version
from scenarios.format import Scenario
from scenarios.resend import Submitter, next_done
from scenarios.search import (
    Pending,
    Search,
    ask,
    fail_stale,
    finished,
    history,
    meta,
    new_client,
    open_study,
    record,
    run_point,
    table,
)
from scenarios.searchmethods import method
from scenarios.searchspace import SearchError


def run_search(s: Search, workers: int | None = None, scheduler: str | None = None,
               progress: bool = False, timeout: float = 10.0,
               compare: Search | None = None,
               warn: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Run the search ``s`` (and, with ``compare``, the random baseline on the same budget)
    and write its outputs; returns ``search.parquet``'s table."""
    from scenarios.sweep import Cluster

    # the cluster first: a scheduler that cannot be reached, or has no workers, is one line
    # before anything is written
    cl = Cluster(workers, scheduler, timeout)
    made = not s.out.exists()
    try:
        root = writable_dir(s.out, "--out", SearchError)
        lock = _hold(root, s)
    except BaseException:
        cl.close()
        raise
    try:
        return _search(s, cl, root, progress, compare, warn, lock is not None)
    except SearchError:  # (the study could not be opened): a folder made for it goes again
        if made:
            with contextlib.suppress(OSError):
                root.rmdir()
        raise
    finally:
        unlock_dir(lock)


def _hold(root: Path, s: Search) -> int | None:
    """``--out`` held by this search until it ends (docs/search.md, The database): a second
    client in the same folder would take the first's runs in flight for a killed client's."""
    return hold_dir(root, "--out", s.out, SearchError, "another shipcosim search {pid}is "
                    "running in it; two searches of one study need an --out each (and the "
                    "same --storage)")


def _search(s: Search, cl: Any, root: Path, progress: bool, compare: Search | None,
            warn: Callable[[str], None] | None, held: bool = True) -> pd.DataFrame:
    """:func:`run_search` once the cluster is up and ``--out`` is this search's (``held``:
    locked, so what a killed search left half-written there can go)."""
    try:
        if held:  # the half-written files of its outputs (never the database: SQLite's)
            from scenarios.outputs import remove_stale, say_removed
            from scenarios.search import OUR_FILES

            say_removed(remove_stale(root, (), [n for n in OUR_FILES if n != "worst"]),
                        s.out, "search", warn)
        study = open_study(s)
        base = open_study(compare) if compare is not None else None
        client = new_client()
        fail_stale(s, study, client)
    except BaseException:
        cl.close()
        raise
    tb = None
    try:
        _loop(s, study, cl, client, progress)
        if compare is not None and base is not None:
            _loop(compare, base, cl, client, progress)
    except KeyboardInterrupt as e:
        from cosim.interrupt import requested
        from scenarios.study import RunInterrupted

        _fail_mine(study, client)
        if base is not None:
            _fail_mine(base, client)
        done = [str(t.number) for t in study.get_trials(deepcopy=False)
                if t.state.name == "COMPLETE"]
        raise RunInterrupted(requested() or str(e) or "SIGINT", done, s.budget, root,
                             "search") from None
    finally:
        cl.close()
        t = table(s, study)
        atomic_write(root / "search.parquet", lambda p: t.to_parquet(p, index=False))
        if base is not None and compare is not None:
            tb = table(compare, base)
            atomic_write(root / "search_random.parquet",
                         lambda p: tb.to_parquet(p, index=False))
    try:
        _outputs(s, t, tb, warn)
    except KeyboardInterrupt as e:  # the runs are kept: only the outputs after them are not
        from cosim.interrupt import requested
        from scenarios.study import RunInterrupted

        raise RunInterrupted(requested() or str(e) or "SIGINT", [], len(t), root,
                             "outputs") from None
    return t


def _fail_mine(study: Any, client: str) -> None:
    """This client's trials in flight are failed (an interrupted search leaves no trial
    running that nobody will finish)."""
    from optuna.trial import TrialState

    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if meta(t).get("client") == client:
            study.tell(t.number, state=TrialState.FAIL)


def _loop(s: Search, study: Any, cl: Any, client: str, progress: bool) -> None:
    """Candidates until the study holds ``budget`` finished runs (docs/search.md): ``cem``
    and ``cmaes`` a whole batch at a time, each learning from the last; ``random`` and
    ``tpe`` keep the cluster fed, asked for more while half a batch is still in flight (a
    barrier at each batch's end left the workers idle while the last results were written)."""
    from dask.distributed import as_completed

    from cosim.interrupt import check
    from scenarios.sweep import run_task, ship_specs

    feed = _Feed(s, study, client)
    bar = _bar(s, study) if progress else None
    # the ship's files go to the workers once, and stay there for the whole search
    centre = _centre(s)
    specs, blobs = ship_specs([centre], None, None)
    spec = specs[centre.run_id]
    sub = Submitter(cl.client, blobs, run_task, False, s.plugins)
    ac = as_completed()
    try:
        while True:
            if not sub.futs or (feed.streams and len(sub.futs) <= s.batch // 2):
                for t in feed.more(len(sub.futs)):
                    r = run_point(s, t)
                    ac.add(sub.submit((t, r, time.perf_counter()), r, spec))
                if not sub.futs:
                    break
            f = next_done(ac, sub.futs)
            t, r, t0 = sub.futs.pop(f)
            result = _result(sub, f, r)
            if result is None:  # lost by the cluster: sent again (scenarios.resend)
                ac.add(sub.submit((t, r, t0), r, spec))
                continue
            feed.done(t, record(s, study, t, result, time.perf_counter() - t0))
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(_best(study))
            check()
    finally:
        if bar is not None:
            bar.close()


class _Feed:
    """The candidates of a search's method: :meth:`more` asks for the next ones, given how
    many of this client's are in flight; a method that learns from results (``cem``,
    ``cmaes``) is told the last batch's values first."""

    def __init__(self, s: Search, study: Any, client: str) -> None:
        self.s, self.study, self.client = s, study, client
        self.meth = None if s.method == "tpe" else method(s.method, len(s.params), s.seed,
                                                          s.batch)
        trials = study.get_trials(deepcopy=False)
        if self.meth is not None:
            self.meth.replay(history(s, study, trials))
        self.streams = self.meth is None or self.meth.streams
        self.batch = max([int(meta(t).get("batch", -1)) for t in trials] + [-1]) + 1
        self.asked: list[Pending] = []
        self.values: dict[int, float] = {}

    def done(self, t: Pending, value: float) -> None:
        if not self.streams:
            self.values[id(t)] = value

    def more(self, in_flight: int) -> list[Pending]:
        """The next candidates (none when the budget is reached, counting every client's
        finished and running trials and this client's in flight)."""
        s, meth = self.s, self.meth
        if meth is not None and not self.streams and self.asked:
            meth.tell([s.point(t.params) for t in self.asked],
                      [self.values[id(t)] for t in self.asked])
        self.asked, self.values = [], {}
        trials = self.study.get_trials(deepcopy=False)
        done, running = finished(self.study, trials)
        # tpe's candidates in flight are running trials of the study; the others' are not
        outside = 0 if meth is None else in_flight
        n = min(s.batch - in_flight, s.budget - done - running - outside)
        if n <= 0:
            return []
        self.asked = ask(s, self.study, meth, n, self.client, self.batch, trials, outside)
        self.batch += 1
        return self.asked


def _centre(s: Search) -> Any:
    return run_point(s, Pending({p.name: 0.5 * (p.lo + p.hi) for p in s.params}, {}))


def _result(sub: Submitter, fut: Any, run: Any) -> dict[str, Any] | None:
    """A run's result, ``None`` to send it again (the cluster lost it), or a failed row when
    it failed for good (lost every time, a worker it killed, an error of the cluster)."""
    try:
        out = sub.outcome(fut, id(run))
    except Exception as e:
        out = f"{type(e).__name__}: {e}"
    if out is None or isinstance(out, dict):
        return out
    return {"row": {"id": run.scenario.id, "stop_reason": "error", "error": " ".join(
        out.split())}, "encounters": []}


def _bar(s: Search, study: Any) -> Any:
    from tqdm import tqdm

    done, _ = finished(study)
    return tqdm(total=s.budget, initial=min(done, s.budget), desc=f"search {s.method}",
                unit="run", file=sys.stderr)


def _best(study: Any) -> str:
    try:
        return f"best {study.best_value:.4g}"
    except ValueError:
        return "no run finished"


# =============================================================================== outputs
def _outputs(s: Search, t: pd.DataFrame, base: pd.DataFrame | None,
             warn: Callable[[str], None] | None) -> None:
    root = s.out
    worst = t[t["objective"].notna()].sort_values("objective", kind="stable").head(s.keep)
    scs = [_worst_case(s, row, i) for i, (_, row) in enumerate(worst.iterrows(), start=1)]
    if scs:
        csv, tg = suite_text(scs)
        atomic_write(root / "worst.csv", lambda p: p.write_text(csv))
        atomic_write(root / "worst.targets.csv", lambda p: p.write_text(tg))
    else:  # an earlier search's worst suite is not this one's
        for name in ("worst.csv", "worst.targets.csv"):
            (root / name).unlink(missing_ok=True)
    meta = {"command": ["shipcosim", *s.argv], "version": version(),
            "python": sys.version.split()[0], "seed": s.seed, "method": s.method,
            "objective": s.objective, "budget": s.budget, "batch": s.batch,
            "storage": s.storage, "study": s.study, **_ship(s),
            "params": [[p.name, p.lo, p.hi] for p in s.params], "packages": _versions()}
    atomic_write(root / "search.json", lambda p: p.write_text(json.dumps(meta, indent=2) + "\n"))
    _progress_figure(t, base, root / "progress.png", s)
    _worst_run(root, bool(scs), warn)


def _worst_run(root: Path, have: bool, warn: Callable[[str], None] | None) -> None:
    """``worst/``, the run of ``worst.csv``, made aside and put in place whole
    (docs/search.md, Outputs): it holds exactly this search's worst cases (not also an earlier
    search's with a larger ``--keep``), and an interrupted one leaves the last whole one."""
    import tempfile

    from cosim.interrupt import remove_tree
    from scenarios.study import run_file

    for old in root.glob(".worst.*"):  # what a search killed while it swapped left behind
        if old.is_dir() and not old.is_symlink():
            remove_tree(old)
    stage = Path(tempfile.mkdtemp(prefix=".worst.", dir=root))
    try:
        if have:
            run_file(root / "worst.csv", out=stage / "worst", warn=warn)
        if (root / "worst").is_dir():
            (root / "worst").rename(stage / "old")
        if have:
            (stage / "worst").rename(root / "worst")
    finally:
        remove_tree(stage)


def _worst_case(s: Search, row: pd.Series, rank: int) -> Scenario:
    import dataclasses

    from scenarios.searchspace import apply

    sc = apply(s.scenario, s.params, {p.name: float(row[p.name]) for p in s.params})
    return dataclasses.replace(sc, id=f"{s.scenario.id}_worst{rank}")


def suite_text(scs: Sequence[Scenario]) -> tuple[str, str]:
    """A scenario file and its targets file that give back ``scs`` exactly (every number
    written as Python's ``repr``, paths absolute)."""
    from scenarios.format import OBSTACLE, REQUIRED

    opt_cols = sorted({k for sc in scs for k in sc.opts})
    fmu_cols = sorted({k for sc in scs for k in sc.fmu_start})
    head = [*REQUIRED[:-1], *OBSTACLE, "dt", *opt_cols, *[f"fmu:{k}" for k in fmu_cols]]
    lines = [",".join(head)]
    for sc in scs:
        ob = [repr(float(v)) for v in sc.obstacle] if sc.obstacle else ["", "", ""]
        cells = [sc.id, sc.vessel, sc.barrier, sc.nominal, *(repr(float(v)) for v in
                                                              (*sc.start, *sc.end)), *ob,
                 repr(float(sc.dt))]
        for k in opt_cols:
            v = sc.opts.get(k)
            if v is None:
                cells.append("")
            elif k in ("ship_fmu", "ports"):
                cells.append(str(sc.file_column(k)))
            else:
                cells.append(repr(float(v)) if isinstance(v, float) else str(v))
        cells += [repr(float(sc.fmu_start[k])) if k in sc.fmu_start else "" for k in fmu_cols]
        lines.append(",".join(cells))
    tl = ["id,target,x,y,course,speed,r,model,t_start"]
    for sc in scs:
        for t in sc.targets:
            nums = ",".join(repr(float(v)) for v in (t.x, t.y, t.course, t.speed, t.r))
            tl.append(f"{sc.id},{t.name},{nums},{t.model},{float(t.t_start)!r}")
    return "\n".join(lines) + "\n", "\n".join(tl) + "\n"


def _ship(s: Search) -> dict[str, str]:
    """The ship the search's runs ran on, for ``search.json``: its label and SHA-256 (the
    project's plant, or the case's ``ship_fmu``; of a plant of several FMUs, each member's,
    joined by commas, as ``sweep.parquet`` gives them)."""
    from scenarios.sweep import ship_specs

    centre = _centre(s)
    spec = ship_specs([centre], None, None)[0][centre.run_id]
    return {"fmu_sha256": spec.sha or ",".join(spec.blobs),
            "ship": "the project's plant" if spec.kind == "own" else spec.label}


def _versions() -> dict[str, str]:
    from importlib.metadata import version as v

    out = {}
    for pkg in ("optuna", "cma", "scikit-learn", "dask", "numpy"):
        try:
            out[pkg] = v(pkg)
        except Exception:
            out[pkg] = "missing"
    return out


def _progress_figure(t: pd.DataFrame, base: pd.DataFrame | None, path: Path,
                     s: Search) -> None:
    """The objective against the runs, the best so far and the failure threshold; the random
    baseline's best so far beside it (``--compare random``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for df, label, c in ((t, s.method, "C0"), (base, "random", "C1")):
        if df is None or not len(df):
            continue
        v = df.sort_values("trial")["objective"].to_numpy()
        n = range(1, len(v) + 1)
        if label == s.method:
            ax.plot(n, v, ".", color=c, alpha=0.5, label=f"{label}: each run")
        best = pd.Series(v).cummin().to_numpy()
        ax.step(n, best, where="post", color=c, label=f"{label}: best so far")
    ax.axhline(0.0, color="r", lw=1, ls="--", label="failure below 0")
    ax.set_xlabel("runs")
    ax.set_ylabel(s.objective)
    ax.set_title(f"search {s.scenario.id}: {s.method}, {len(t)} runs")
    ax.legend(fontsize=8)
    fig.tight_layout()

    def write(p: Path) -> None:
        fig.savefig(p, dpi=100)

    atomic_write(path, write)
    plt.close(fig)


def closing_line(s: Search, t: pd.DataFrame, out: str) -> tuple[str, int]:
    """The line a search ends with (docs/search.md) and its runs that stopped on an error:
    the failures, those runs, the least objective (for ``time_lost``, said to be the threshold
    less the seconds lost) and the worst suite kept."""
    fails = int((t["objective"] < 0).sum())
    errors = int((t["stop_reason"] == "error").sum()) if "stop_reason" in t else 0
    best = t["objective"].min() if len(t) else float("nan")
    least = (f"least objective {best:.4g} (time_lost: {s.threshold:g} s less the seconds "
             "lost)" if s.objective == "time_lost" else f"least {s.objective} {best:.4g}")
    if pd.isna(best):
        least = "no objective (no run finished without an error)"
    kept = min(s.keep, int(t["objective"].notna().sum()))
    worst = f"the worst {kept} in {out}/worst.csv" if kept else "no worst suite kept"
    stopped = f"{errors} stopped on an error" + (" (search.parquet, column error)"
                                                  if errors else "")
    return (f"{len(t)} runs in {out}/search.parquet; {fails} failures (objective < 0); "
            f"{stopped}; {least}; {worst}"), errors


def compare_of(s: Search) -> Search:
    """The random baseline of ``s``: the same box, budget and seed, its own study."""
    import dataclasses

    return dataclasses.replace(s, method="random", study=f"{s.study}-random-baseline")

