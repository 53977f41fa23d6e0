"""The main job: run a scenario file and write its results (``shipcosim run``).

Everything is checked before the first case runs (the file, the case selection, the ship and
port map, the output folder, the memory and disk budget); then the cases run one by one and
after each one its folder and ``summary.csv`` are written atomically (``docs/outputs.md``).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Collection, Iterable
from concurrent.futures import BrokenExecutor, CancelledError
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from cosim.errors import BudgetError, OutputError, UserError
from cosim.execution import record_width
from cosim.files import hold_dir, unlock_dir
from cosim.interrupt import check, deferred, remove_tree, requested
from cosim.system import System
from guidance.ports import PortMap
from guidance.vessels import VirtualVessel
from scenarios.figures import plot_case, replace_df, thin
from scenarios.htmlreport import replay_frames
from scenarios.outputs import (
    ENCOUNTERS,
    RUN_MARKER,
    SUMMARY,
    prepare,
    remove_stale,
    say_removed,
)
from scenarios.report import (
    OUTPUTS,
    REPORT,
    format_summary,
    write_case,
    write_case_replay,
    write_report_file,
    write_summary,
)
from scenarios.scenario import (
    Result,
    Scenario,
    ScenarioError,
    build,
    default_design_warning,
    dropped_current,
    load,
    prerun_warnings,
    record_of,
    run_scenario,
    select,
    t_end_of,
)
from scenarios.targets import companion

__all__ = ["run_file", "run_scenario", "Result", "ScenarioError", "RunInterrupted",
           "DEFAULT_MAX_MEMORY", "parse_size"]

#: the default memory budget of one case (``--max-memory``)
DEFAULT_MAX_MEMORY = 4 * 1024**3
#: bytes a recorded value takes in timeseries.csv (17 significant digits and a comma) and
#: in timeseries.parquet, used for the disk estimate
_CSV_BYTES, _PARQUET_BYTES = 24, 8


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run; ``completed`` lists the cases written before it."""

    def __init__(self, signame: str, completed: list[str], total: int,
                 out: Path | None, what: str = "cases") -> None:
        super().__init__(signame)
        self.signame, self.completed, self.total, self.out = signame, completed, total, out
        self.what = what


def parse_size(text: str) -> int:
    """``"4G"``, ``"512M"``, ``"2GiB"``, ``"1e9"`` -> bytes (powers of 1024 for K/M/G/T)."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)(?:i?B)?\s*",
                     text, re.IGNORECASE)
    if not m:
        raise UserError(f"--max-memory {text!r}: write a size such as 4G, 512M or 2e9")
    x = float(m.group(1)) * 1024 ** " KMGT".index(m.group(2).upper() or " ")
    if not (x > 0 and math.isfinite(x)):
        raise UserError(f"--max-memory {text!r}: must be positive")
    return int(x)


@dataclass(frozen=True)
class Budget:
    """What one case will need: communication steps, peak memory and disk [bytes]."""

    steps: int
    memory: int
    disk: int


def budget(sc: Scenario, width: int) -> Budget:
    """Estimate from ``dt``, ``t_end`` and the recorded columns (``docs/outputs.md``): the
    recorder holds ``width`` values per row, the DataFrame a copy of the recorded columns and
    the metrics about two more; the disk holds them as CSV and Parquet."""
    steps = math.ceil(t_end_of(sc) / sc.dt - 1e-9)
    rows = steps + 1
    cols = len(record_of(sc)) + 3 * len(sc.targets) + 6
    return Budget(steps, int(rows * (width + 3 * cols) * 8),
                  int(rows * cols * (_CSV_BYTES + _PARQUET_BYTES)))


def gib(n: float) -> str:
    """A size in bytes as the budget messages say it: GiB from 1 GiB, else MiB."""
    return f"{n / 1024**3:.3g} GiB" if n >= 1024**3 else f"{n / 1024**2:.3g} MiB"


def _check_budget(sc: Scenario, b: Budget, max_memory: int, free: int | None) -> None:
    where = sc.where
    if b.memory > max_memory:
        raise BudgetError(f"{where}: columns dt, t_end: {b.steps:,} steps would need about "
                          f"{gib(b.memory)} of memory, above the limit of {gib(max_memory)} "
                          "(raise dt, lower t_end, or raise --max-memory)")
    if free is not None and b.disk > free:
        raise BudgetError(f"{where}: columns dt, t_end: {b.steps:,} steps would write about "
                          f"{gib(b.disk)}, but only {gib(free)} are free in the output "
                          "directory")


def _inputs(path: str | Path, scenarios: list[Scenario], ship: str | Path | None,
            ports: str | Path | None, targets: str | Path | None = None) -> list[Path]:
    ins = [Path(path), companion(path)] + [Path(p) for p in (ship, ports, targets)
                                           if p is not None]
    for sc in scenarios:
        ins += [sc.file_column(k) for k in ("ship_fmu", "ports") if k in sc.opts]
    return ins


def expected_duration(sc: Scenario) -> float:
    """How long the case should take in simulated time: the path length at ``u_d``, capped by
    ``t_end`` (the progress bar's total)."""
    length = math.hypot(sc.end[0] - sc.start[0], sc.end[1] - sc.start[1])
    return min(length / sc.config.vs.u_d, t_end_of(sc))


class _Progress:
    """A case's progress: a bar on a terminal (its total the expected duration, completed at
    the stop with the stop reason, then the writing), plain lines otherwise."""

    def __init__(self, sc: Scenario) -> None:
        self.sc, self.tty = sc, sys.stderr.isatty()
        self.bar = None
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=max(1, round(expected_duration(sc))), desc=f"case {sc.id}",
                            unit="s sim", file=sys.stderr, leave=True, dynamic_ncols=True)
        else:
            print(f"case {sc.id}: running (about {expected_duration(sc):.0f} s simulated)",
                  file=sys.stderr, flush=True)

    def update(self, t: float) -> None:
        if self.bar is not None:
            self.bar.n = min(round(t), self.bar.total)
            self.bar.refresh()

    def stopped(self, res: Result) -> None:
        t = float(res.df.index[-1]) if len(res.df) else 0.0
        if self.bar is not None:
            self.bar.total = max(round(t), 1)
            self.bar.n = self.bar.total
            self.bar.set_postfix_str(f"{res.stop_reason}; writing")
        else:
            print(f"case {self.sc.id}: {res.stop_reason} at t = {t:.6g} s", file=sys.stderr,
                  flush=True)

    def close(self, res: Result | None) -> None:
        if self.bar is not None:
            if res is not None:
                self.bar.set_postfix_str(res.stop_reason)
            self.bar.close()


def run_file(path: str | Path, cases: Iterable[str] | None = None,
             out: str | Path | None = None, ship: str | Path | None = None,
             ports: str | Path | None = None, figures: bool = True,
             progress: bool = False, max_memory: int = DEFAULT_MAX_MEMORY,
             warn: Callable[[str], None] | None = None,
             targets: str | Path | None = None, fmt: str = "png",
             outputs: Iterable[str] = OUTPUTS) -> list[Result]:
    """Run the cases of a scenario CSV; with ``out``, write every case and ``summary.csv``.

    The file, the case selection, ``ship``, ``ports``, the output folder and each case's
    memory and disk budget are all checked before anything is run or written: invalid input
    raises a :class:`~cosim.errors.UserError` and leaves no output behind.  ``warn`` receives
    the pre-run warnings (the discrete-time barrier's limits).  ``outputs`` names what is
    written (``parquet``, ``csv``, ``figures``, ``report``; figures in ``fmt``).  SIGINT (and
    SIGTERM, where the caller turns it into ``KeyboardInterrupt``) raise
    :class:`RunInterrupted` after the cleanup, with ``summary.csv`` describing exactly the
    case folders present."""
    scenarios = select(load(path, targets), cases, str(path))
    ship, pm = _ship_and_map(ship, ports)
    systems = _build_all(scenarios, ship, pm)
    # --no-figures is the figures left out of the outputs: one flag below, not two
    outs = tuple(o for o in outputs if figures or o != "figures")
    figs = "figures" in outs
    wide = (["comparison.png"] if figs else []) + ([REPORT] if "report" in outs else [])
    root = (prepare(out, [sc.id for sc in scenarios],
                    _inputs(path, scenarios, ship, ports, targets), (SUMMARY, ENCOUNTERS, *wide))
            if out is not None else None)
    # one command at a time writes into a folder: a second is one line, exit 2
    lock = hold_dir(root, "--out", out, OutputError) if root is not None else None
    try:
        _check_budgets(scenarios, systems, root, max_memory)
        if lock is not None and root is not None:  # (a refused run touches nothing)
            say_removed(remove_stale(root, [sc.id for sc in scenarios],
                                     (SUMMARY, ENCOUNTERS, RUN_MARKER, *wide)), out, "run", warn)
        _prerun_warnings(scenarios, ship, pm, warn or (lambda m: None))
        return _run_cases(scenarios, systems, ship, pm, root, outs, fmt, progress, warn)
    finally:
        unlock_dir(lock)


def _prerun_warnings(scenarios: list[Scenario], ship: str | Path | None, pm: PortMap | None,
                     warn: Callable[[str], None]) -> None:
    for sc in scenarios:
        extra = [w for w in (dropped_current(sc, ship, pm),
                             default_design_warning(sc, ship, pm)) if w]
        for w in [*prerun_warnings(sc), *extra]:
            warn(w)


def _run_cases(scenarios: list[Scenario], systems: list[tuple[System, VirtualVessel]],
               ship: str | Path | None, pm: PortMap | None, root: Path | None,
               outs: tuple[str, ...], fmt: str, progress: bool,
               warn: Callable[[str], None] | None) -> list[Result]:
    """:func:`run_file` once everything is checked: the cases one after the other, each
    written as it ends (by the drawing workers), then the summary and the report."""
    figs = "figures" in outs
    results: list[Result] = []
    pool = (figs or "report" in outs) and len(scenarios) > 1
    pipe = _Writer(root, pool, fmt, outs, results, warn) if root else None
    try:
        for sc, built in zip(scenarios, systems):
            res = _case(sc, built, ship, pm, progress)
            if pipe is None:
                results.append(res)
            else:
                pipe.submit(res)
            check()  # a signal during the writing: stop before the next case
        if pipe is not None:
            pipe.drain()
        if root is not None:
            write_summary(results, root, report="report" in outs,
                          pool=pipe.pool if pipe is not None else None,
                          comparison=figs,
                          report_pool=pipe.replays if pipe is not None else None)
    except KeyboardInterrupt as e:
        _interrupted(pipe, root, outs, results)
        raise RunInterrupted(requested() or str(e) or "SIGINT", [r.scenario.id for r in results],
                             len(scenarios), root) from None
    finally:
        if pipe is not None:
            pipe.close()
    return results


def _ship_and_map(ship: str | Path | None, ports: str | Path | None
                  ) -> tuple[str | Path | None, PortMap | None]:
    """``--ship`` and ``--ports`` as the run uses them: a port map with a ``[plant]`` section
    is the ship itself when ``--ship`` is not given (docs/ports.md)."""
    if ports is None:
        return ship, None
    if ship is None:
        pm = PortMap.load(ports) if Path(ports).is_file() else None
        if pm is None or pm.plant is None:
            raise ScenarioError("--ports needs --ship (the project's plant has its own map), "
                                "or a [plant] section in the port map")
        return ports, pm
    return ship, PortMap.load(ports)


def _check_budgets(scenarios: list[Scenario], systems: list[tuple[System, VirtualVessel]],
                   root: Path | None, max_memory: int) -> None:
    free = shutil.disk_usage(root).free if root is not None else None
    for sc, (system, _) in zip(scenarios, systems):
        width = record_width(system, record_of(sc, system))
        _check_budget(sc, budget(sc, width), max_memory, free)


def _interrupted(pipe: _Writer | None, root: Path | None, outs: tuple[str, ...],
                 results: list[Result]) -> None:
    """After SIGINT/SIGTERM: the cases already simulated are written (a second signal skips
    that), then the summary and the report describe the folders present."""
    if pipe is not None:
        pipe.abort()
    if root is None:
        return
    with deferred():  # the last case folder may be in place, its summary row not yet
        write_summary(results, root, report=False)
    if "report" in outs:
        try:  # the report of what is there; a second signal leaves the old one whole
            write_report_file(root)
        except (KeyboardInterrupt, OSError, UserError):
            pass


def _worker_start(report: bool) -> None:
    """A drawing worker gives way to the simulation (``nice``): the cases run at full speed
    and the figures use the CPU time left, then every core once the last case has run.  It
    imports its plotting libraries while the first case simulates (the pool is started
    before it)."""
    try:
        os.nice(10)
    except (AttributeError, OSError):
        pass
    _orphan_watch()
    if report:  # the replays' and the report's worker: Bokeh only
        import bokeh.embed
        import bokeh.plotting  # noqa: F401
    else:
        import matplotlib.figure  # noqa: F401


def _orphan_watch(every: float = 0.5) -> None:
    """A drawing worker ends itself within ``every`` seconds of its parent's end: a run
    killed by SIGKILL cannot shut its pool down, and the workers, waiting for work that never
    comes, would otherwise live on for ever (docs/outputs.md)."""
    import threading

    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(0)

    threading.Thread(target=watch, name="orphan-watch", daemon=True).start()


#: a case's figures in two halves of about equal drawing time, one per worker process,
#: the replay with the first: the last case's figures take half as long after its run
_HALVES = (("trajectory", "closeup", "tracking_errors", "clearance"),
           ("forces", "velocities", "yaw_course", "vs_inputs"))


def _draw(res: Result, stage: str, fmt: str, figures: Collection[str], replay: bool) -> str:
    """A worker process draws the case's ``figures`` into ``stage/figures`` and, with
    ``replay``, makes its ``stage/replay.json``."""
    if figures:
        plot_case(res, Path(stage) / "figures", fmt, figures)
    if replay:
        write_case_replay(res, Path(stage))
    return stage


class _Writer:
    """Writes the case folders while the next cases simulate: worker processes draw each
    case's figures (two, a half each) and make its replay (a third, the only one that
    imports Bokeh); at most one case per drawing worker in flight beside the one simulating,
    each folder written whole and in order (``docs/outputs.md``).  ``results`` grows as the
    folders land.  A worker that dies (the out-of-memory killer, a crash in a plotting
    library) costs no case: ``warn`` is told once, and this process draws from then on."""

    def __init__(self, root: Path, pool: bool, fmt: str, outputs: tuple[str, ...],
                 results: list[Result], warn: Callable[[str], None] | None = None) -> None:
        self.root, self.fmt, self.outputs, self.results = root, fmt, outputs, results
        self.warn = warn
        self.pending: list[tuple[Result, list[Any], Path | None]] = []
        self.pool: Any = None
        self.replays: Any = None
        self.depth = 1
        if pool:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            if "figures" in outputs:
                import matplotlib  # imported once here, inherited by the forked workers

                matplotlib.use("Agg")
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            workers = max(1, min(2, os.cpu_count() or 1)) if "figures" in outputs else 1
            if "figures" in outputs:  # (a report alone needs only the replays' worker)
                self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                                initializer=_worker_start, initargs=(False,))
            if "report" in outputs:
                self.replays = ProcessPoolExecutor(max_workers=1, mp_context=ctx,
                                                   initializer=_worker_start,
                                                   initargs=(True,))
            for p in (self.pool, self.replays):  # started now, not after the first case
                if p is not None:
                    p.submit(int)
            self.depth = workers  # cases drawn while the next one simulates

    def submit(self, res: Result) -> None:
        fut: list[Any] = []
        stage = None
        if (self.pool is not None or self.replays is not None) and len(res.df):
            stage = Path(tempfile.mkdtemp(prefix=f".{res.scenario.id}.", suffix=".figs",
                                          dir=self.root))
            # the workers get the rows they draw, not the whole series: a sixth of it to
            # pickle and send for the figures (thinned, every column's extremes kept), 600
            # rows for the replay
            try:
                if self.pool is not None:
                    light = replace_df(res, thin(res.df))
                    fut += [self.pool.submit(_draw, light, str(stage), self.fmt, half, False)
                            for half in _HALVES]
                if self.replays is not None:
                    frames = replace_df(res, replay_frames(res.df))
                    fut.append(self.replays.submit(_draw, frames, str(stage), self.fmt, (),
                                                   True))
            except BrokenExecutor as e:  # (a worker died before this case was sent)
                self._lost(e)
                fut = []  # what the other pool drew of it is not used either: made here
                remove_tree(stage)
                stage = None
        self.pending.append((res, fut, stage))
        while len(self.pending) > self.depth:
            self._finish(*self.pending.pop(0))

    def drain(self) -> None:
        while self.pending:
            self._finish(*self.pending.pop(0))

    def _finish(self, res: Result, fut: list[Any], stage: Path | None) -> None:
        try:
            try:
                for f in fut:
                    f.result()
            except (BrokenExecutor, CancelledError) as e:  # a worker died, this or another
                self._lost(e)  # pool's; what the workers drew of the case is not used
                if stage is not None:
                    remove_tree(stage)
                    stage = None
            write_case(res, self.root, done=partial(self.results.append, res), fmt=self.fmt,
                       outputs=self.outputs, figures_from=stage)
            write_summary(self.results, self.root, report=False)  # the report at the end
        finally:
            if stage is not None:
                remove_tree(stage)

    def _lost(self, e: BaseException) -> None:
        """A drawing worker died: said once, and the pools let go (this process draws)."""
        if self.pool is None and self.replays is None:
            return
        if self.warn is not None:
            self.warn("a worker process drawing the figures ended abruptly (killed, or it "
                      f"crashed: {' '.join(str(e).split())[:120]}); this run draws the rest "
                      "itself, more slowly, and loses no case")
        for p in (self.pool, self.replays):
            if p is not None:
                p.shutdown(wait=True, cancel_futures=True)
        self.pool = self.replays = None
        self.depth = 1

    def abort(self) -> None:
        """After a signal: write the cases already simulated (their figures are under way),
        unless a second signal says stop now."""
        try:
            self.drain()
        except KeyboardInterrupt:
            pass

    def close(self) -> None:
        for _, fut, stage in self.pending:
            for f in fut:
                f.cancel()
            if stage is not None:
                remove_tree(stage)
        self.pending = []
        for p in (self.pool, self.replays):
            if p is not None:
                p.shutdown(wait=True, cancel_futures=True)
        self.pool = self.replays = None


def _build_all(scenarios: list[Scenario], ship: str | Path | None, pm: PortMap | None
               ) -> list[tuple[System, VirtualVessel]]:
    """Every case's system: wiring, FMU variables, port maps, gains, all checked before
    anything runs; an error names the case's file and row."""
    systems = []
    for sc in scenarios:
        check()
        try:
            systems.append(build(sc, ship, pm))
        except ScenarioError:
            raise
        except UserError as e:
            raise ScenarioError(f"{sc.where}: {e}") from None
    return systems


def _case(sc: Scenario, built: tuple[System, VirtualVessel], ship: str | Path | None,
          pm: PortMap | None, progress: bool) -> Result:
    """Run one case, with its progress bar."""
    bar = _Progress(sc) if progress else None
    res = None
    try:
        res = _run_one(sc, ship, pm, built, bar)
        return res
    finally:
        if bar is not None:
            bar.close(res)


def _run_one(sc: Scenario, ship: str | Path | None, pm: PortMap | None,
             built: tuple[System, VirtualVessel], progress: _Progress | None) -> Result:
    res = run_scenario(sc, ship, pm, progress.update if progress else None, built)
    if progress is not None:
        progress.stopped(res)
    return res


def print_summary(results: list[Result]) -> None:
    """Print the summary table."""
    print(format_summary(results))

