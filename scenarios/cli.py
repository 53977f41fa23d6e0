"""The ``shipcosim`` command line.

exit codes:
  0    every case ran (a warning may have been printed)
  1    a case stopped on a simulation error; its partial results are written
  2    bad input: one line names the file, row, column, variable or path; nothing is written
  3    a bug in shipcosim: the traceback is printed (please report it)
  130  interrupted by SIGINT (Ctrl-C); 143 by SIGTERM. The cases completed before stay
       written and summary.csv describes exactly them
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Callable, Sequence
from typing import Any, cast

from cosim.errors import (
    EXIT_BUG,
    EXIT_CASE_ERROR,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGPIPE,
    EXIT_SIGTERM,
    EXIT_USER_ERROR,
    UserError,
)
from cosim.interrupt import install, requested
from scenarios import version

#: the designs of generated and imported cases (scenarios.imazu.DESIGNS, without importing it)
DESIGN_CHOICES = ("thesis", "colreg", "sbmpc", "sbmpc-unfiltered")
#: the default of ``sweep --max-runs`` (scenarios.sweep.MAX_RUNS, without importing Dask)
MAX_RUNS = 10_000


def _err(msg: str) -> None:
    print(f"shipcosim: error: {' '.join(msg.split())}", file=sys.stderr)


def _build_fmu(args: argparse.Namespace) -> int:
    from fmus.build import build_fmu

    path = build_fmu(args.out, fmi_version=args.fmi_version, label="--out")
    print(path)
    return EXIT_OK


def _run(args: argparse.Namespace) -> int:
    from guidance.plugin import load_plugins
    from scenarios.study import parse_size, run_file

    load_plugins(args.plugin or [])  # before the file: its nominal column names them
    outs = _outputs(args.outputs)
    scenarios, targets, scratch = args.scenarios, args.targets, None
    if _situations(scenarios):  # traffic situations: run as the import would write them
        from scenarios.traffic import load_situations

        if targets:
            raise UserError(f"--targets {targets}: a traffic situation brings its own targets")
        scenarios, targets, scratch = load_situations([args.scenarios])
    try:
        results = run_file(scenarios, args.case, args.out, args.ship, args.ports,
                           figures=not args.no_figures, progress=not args.no_progress,
                           max_memory=parse_size(args.max_memory),
                           warn=lambda m: print(f"shipcosim: warning: {m}", file=sys.stderr),
                           targets=targets, fmt=args.figure_format, outputs=outs)
    finally:
        if scratch is not None:
            scratch.cleanup()
    return _report_run(args, outs, results)


def _situations(path: str) -> bool:
    from scenarios.traffic import is_situation_source

    return is_situation_source(path)


def _report_run(args: argparse.Namespace, outs: tuple[str, ...], results: list[Any]) -> int:
    """Print the summary, the encounters and the warnings of a finished run."""
    from scenarios.report import format_encounters
    from scenarios.study import print_summary

    print_summary(results)
    if any(r.scenario.targets for r in results):
        print("\n" + format_encounters(results))
    if args.no_figures:
        outs = tuple(o for o in outs if o != "figures")
    if args.out:
        per_case = [f for o, f in (("parquet", "timeseries.parquet"), ("csv", "timeseries.csv"),
                                   ("figures", "figures/"), ("report", "replay.json"))
                    if o in outs]
        run_wide = ["summary.csv", "encounters.csv"] + (
            ["comparison.png"] if "figures" in outs else []) + (
            ["report.html"] if "report" in outs else [])
        print(f"\nresults in {args.out}/ (per case: {', '.join(per_case) or 'the marker'}; "
              f"{', '.join(run_wide)})")
    for r in results:
        if r.error:
            print(f"shipcosim: error: case {r.scenario.id}: {r.error}", file=sys.stderr)
    for r in results:
        clear = cast(float, r.metrics.get("min_clearance_vs", 0.0))
        if not r.metrics.get("vs_safe", True) and clear < 0:
            what = "an obstacle or target's circle" if r.scenario.targets else "the obstacle"
            n = cast(int, r.metrics.get("infeasible_steps", 0))
            why = (f" after {n} infeasible QP steps from t = "
                   f"{cast(float, r.metrics['t_first_infeasible']):.6g} s: the QP could not "
                   "keep the promise, which holds on certified steps only "
                   "(docs/equations.md §9)") if n else (
                ": unfiltered (barrier = none), nothing promised it" if r.scenario.barrier
                == "none" else ": the barrier's promise did not hold")
            print(f"shipcosim: warning: case {r.scenario.id}: the VS went "
                  f"{-clear:.3g} m inside {what}{why} (vs_safe = False in summary.csv)",
                  file=sys.stderr)
    for r in results:
        if r.metrics.get("faster_collisions"):
            names = str(r.metrics["faster_collisions"]).replace(";", ", ")
            print(f"shipcosim: warning: case {r.scenario.id}: the own ship collided with "
                  f"{names}, faster than the vessel's u_d = {r.scenario.config.vs.u_d:g} m/s: "
                  "a target that holds a higher speed cannot be outrun (faster_collisions in "
                  "summary.csv)", file=sys.stderr)
    return EXIT_CASE_ERROR if any(r.error for r in results) else EXIT_OK


def _outputs(text: str) -> tuple[str, ...]:
    from scenarios.report import OUTPUTS

    names = tuple(x.strip() for x in text.split(",") if x.strip())
    for n in names:
        if n not in OUTPUTS:
            raise UserError(f"--outputs {text!r}: unknown output {n!r} (choose from "
                            f"{', '.join(OUTPUTS)})")
    return names


def _sweep(args: argparse.Namespace) -> int:
    from scenarios.study import parse_size
    from scenarios.sweep import from_definition, sweep

    if args.study:
        if args.scenarios:
            raise UserError("give either SCENARIOS.csv or --from, not both")
        for flag, v in (("--case", args.case), ("--grid", args.grid),
                        ("--random", args.random), ("--samples", args.samples),
                        ("--seed", args.seed)):
            if v is not None:
                raise UserError(f"{flag} and --from: the definition {args.study} sets the "
                                "cases and axes; edit it, or give SCENARIOS.csv and the flags")
        kw = from_definition(args.study)
        if args.ship is not None or args.ports is not None:
            kw["ship"], kw["ports"] = args.ship, args.ports  # the command line's ship wins
    elif not args.scenarios:
        raise UserError("sweep needs SCENARIOS.csv (or --from DEFINITION.json)")
    else:
        kw = {"path": args.scenarios, "cases": args.case, "grid": args.grid or [],
              "random": args.random or [], "samples": args.samples or 0,
              "seed": args.seed or 0, "ship": args.ship, "ports": args.ports}
    table = sweep(**kw, out=args.out, workers=args.workers, scheduler=args.scheduler,
                  plugins=args.plugin or [],
                  timeseries=not args.no_timeseries, force=args.force,
                  progress=not args.no_progress, timeout=args.timeout,
                  max_runs=args.max_runs, max_memory=parse_size(args.max_memory),
                  definition=args.study,
                  warn=lambda m: print(f"shipcosim: warning: {m}", file=sys.stderr))
    errors = int((table["stop_reason"] == "error").sum()) if len(table) else 0
    n = table.attrs.get("computed", 0)
    print(f"{len(table)} runs in {args.out}/sweep.parquet: {n} computed, {len(table) - n} "
          f"already on disk; {errors} stopped on an error")
    return EXIT_CASE_ERROR if errors else EXIT_OK


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``shipcosim``."""
    p = argparse.ArgumentParser(prog="shipcosim", description=__doc__.split("\n")[0],
                                epilog=__doc__[__doc__.index("exit codes"):],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"shipcosim {version()}")
    sub = p.add_subparsers(dest="command", required=True)
    for add in (_add_build_fmu, _add_run, _add_sweep, _add_generate, _add_import,
                _add_export, _add_scorecard, _add_search, _add_identify):
        add(sub)
    return p


def _add_build_fmu(sub: Any) -> None:
    b = sub.add_parser("build-fmu", help="build the ship plant FMU from source")
    b.add_argument("--out", required=True, help="directory to write the .fmu into")
    b.add_argument("--fmi-version", type=int, choices=(1, 2, 3), default=2,
                   help="FMI version of the FMU (default 2; 1 is Co-Simulation stand-alone)")
    b.set_defaults(func=_build_fmu)


def _add_run(sub: Any) -> None:
    r = sub.add_parser("run", help="run the cases of a scenario CSV and write the results",
                       epilog=__doc__[__doc__.index("exit codes"):],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("scenarios", help="scenario CSV (docs/scenarios.md), or a traffic "
                   "situation file or folder of them (docs/dnv.md)")
    r.add_argument("--case", action="append", metavar="ID",
                   help="run only this case (repeatable; default: all)")
    r.add_argument("--out", default="results", help="output directory (default: results/)")
    r.add_argument("--ship", metavar="FMU", help="another ship plant FMU")
    r.add_argument("--ports", metavar="MAP.toml", help="port map of --ship (docs/ports.md)")
    r.add_argument("--targets", metavar="FILE.csv", help="the targets file (default: "
                   "<stem>.targets.csv beside the scenario file, if there is one)")
    r.add_argument("--no-figures", action="store_true", help="skip the figures (an older "
                   "run's stay)")
    r.add_argument("--figure-format", choices=("png", "pdf", "svg"), default="png",
                   help="the figures' file format (default png)")
    r.add_argument("--outputs", default="parquet,csv,figures,report", metavar="LIST",
                   help="what to write, of parquet,csv,figures,report (default all; what an "
                   "older run wrote and this one does not is kept)")
    r.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_plugin(r)
    r.add_argument("--max-memory", default="4G", metavar="SIZE",
                   help="refuse a case whose estimated memory exceeds SIZE (default 4G)")
    r.set_defaults(func=_run)


def _add_plugin(p: Any) -> None:
    p.add_argument("--plugin", action="append", metavar="FILE.py|MODULE",
                   help="register the nominals (collision-avoidance designs) a Python file "
                   "or module defines, for the nominal column (repeatable; docs/plugins.md)")


def _add_sweep(sub: Any) -> None:
    s = sub.add_parser("sweep", help="run a parameter sweep or Monte Carlo study on Dask",
                       description="docs/sweeps.md", epilog=__doc__[__doc__.index("exit codes"):],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("scenarios", nargs="?", help="scenario CSV (docs/scenarios.md)")
    s.add_argument("--from", dest="study", metavar="DEFINITION.json",
                   help="a sweep definition (sweep.json format), e.g. scenarios/studies/")
    s.add_argument("--case", action="append", metavar="ID", help="sweep only this case")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--grid", action="append", metavar="NAME=v1,v2,...",
                   help="a grid axis over an optional scenario column (several: the product)")
    s.add_argument("--random", action="append", metavar="NAME=lo:hi",
                   help="a uniformly sampled axis (with --samples, --seed)")
    s.add_argument("--samples", type=int, default=None, help="points drawn for --random")
    s.add_argument("--seed", type=int, default=None, help="seed of the random points "
                   "(default 0)")
    s.add_argument("--workers", type=int, help="embedded LocalCluster processes "
                   "(default: the machine's cores)")
    s.add_argument("--max-runs", type=int, default=MAX_RUNS, metavar="N",
                   help=f"refuse a sweep of more runs (default {MAX_RUNS:,})")
    s.add_argument("--max-memory", default="4G", metavar="SIZE",
                   help="refuse a run whose estimated memory exceeds SIZE (default 4G)")
    s.add_argument("--scheduler", metavar="ADDRESS", help="use a running Dask scheduler")
    s.add_argument("--no-timeseries", action="store_true", help="keep only the summary rows")
    s.add_argument("--resume", action="store_true", help="skip runs on disk (the default)")
    s.add_argument("--force", action="store_true", help="rerun the runs already on disk")
    s.add_argument("--ship", metavar="FMU", help="another ship plant FMU")
    s.add_argument("--ports", metavar="MAP.toml", help="port map of --ship")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_plugin(s)
    s.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for --scheduler (default 10)")
    s.set_defaults(func=_sweep)


def _add_import(sub: Any) -> None:
    m = sub.add_parser("import", help="turn traffic situations into a scenario file and its "
                       "targets file (docs/dnv.md)")
    m.add_argument("format", choices=("trafficgen",), help="trafficgen: DNV's Ship Traffic "
                   "Generator's situation files (maritime-schema JSON)")
    m.add_argument("sources", nargs="+", metavar="SRC", help="situation files or folders of "
                   "them (*.json)")
    m.add_argument("--out", required=True, metavar="FILE.csv", help="the scenario file to "
                   "write (FILE.targets.csv beside it)")
    m.add_argument("--design", choices=DESIGN_CHOICES, default="colreg",
                   help="the own ship's design (default colreg: the variable-speed unicycle "
                   "with the COLREG nominal; sbmpc: with SB-MPC under the barrier; "
                   "sbmpc-unfiltered: SB-MPC alone)")
    m.add_argument("--margin", type=float, default=100.0, metavar="M", help="added to half "
                   "the two ships' lengths for each target's radius [m] (default 100)")
    m.add_argument("--force", action="store_true", help="replace the files if they exist")
    m.set_defaults(func=_import)


def _import(args: argparse.Namespace) -> int:
    from scenarios.traffic import import_situations, situation_files, write

    cases = import_situations(args.sources, args.design, args.margin)
    a, b = write(cases, args.out, force=args.force, inputs=situation_files(args.sources))
    print(f"{len(cases)} situations\n{a}\n{b}")
    return EXIT_OK


def _add_export(sub: Any) -> None:
    e = sub.add_parser("export", help="write the cases of a scenario file as traffic "
                       "situations (docs/dnv.md)")
    e.add_argument("format", choices=("trafficgen",), help="trafficgen: maritime-schema JSON "
                   "as DNV's Ship Traffic Generator writes it")
    e.add_argument("scenarios", help="scenario CSV with targets")
    e.add_argument("--out", required=True, metavar="DIR", help="folder for <id>.json")
    e.add_argument("--margin", type=float, default=100.0, metavar="M", help="the margin the "
                   "radii hold beyond half the two ships' lengths [m] (default 100)")
    e.add_argument("--force", action="store_true", help="replace the files if they exist")
    e.set_defaults(func=_export)


def _export(args: argparse.Namespace) -> int:
    from scenarios.traffic import export

    for p in export(args.scenarios, args.out, args.margin, args.force):
        print(p)
    return EXIT_OK


def _add_generate(sub: Any) -> None:
    g = sub.add_parser("generate", help="write a standard suite of encounters as a scenario "
                       "file and its targets file")
    g.add_argument("suite", choices=("imazu", "trafficgen"), help="imazu: the 22 Imazu "
                   "encounters (docs/equations.md §9e); trafficgen: situations made by DNV's "
                   "trafficgen, imported (docs/dnv.md; pip install -e '.[traffic]')")
    g.add_argument("--speed", type=float, default=None, metavar="U",
                   help="own-ship speed [m/s] (default: the thesis ship's u_d)")
    g.add_argument("--r", type=float, default=200.0, metavar="R",
                   help="targets' safety radius [m] (default 200)")
    g.add_argument("--design", choices=DESIGN_CHOICES, default=None,
                   help="thesis: unicycle + modified obstacle + LOS (imazu.csv; imazu's "
                   "default); colreg: the variable-speed unicycle with the COLREG nominal "
                   "(imazu_colreg.csv; trafficgen's default)")
    g.add_argument("--situations", metavar="INPUT", help="trafficgen: its situation inputs "
                   "(a file or folder) or a table like scenarios/dnv_inputs.csv")
    g.add_argument("--own-ship", metavar="F", help="trafficgen: the own ship's static file "
                   "(default: the baseline's)")
    g.add_argument("--targets", metavar="DIR", help="trafficgen: the target ships' static "
                   "files (default: the baseline's three)")
    g.add_argument("--seed", type=int, default=0, help="trafficgen: the seed of its random "
                   "choices (default 0)")
    g.add_argument("--margin", type=float, default=100.0, metavar="M",
                   help="trafficgen: added to half the two ships' lengths [m] (default 100)")
    g.add_argument("--table", metavar="FILE.csv", help="another table of the same shape: "
                   "columns case,courses (degrees, '*' after a target we overtake)")
    g.add_argument("--out", required=True, help="imazu: the directory for imazu.csv and "
                   "imazu.targets.csv; trafficgen: FILE.csv (FILE.targets.csv beside it)")
    g.add_argument("--force", action="store_true", help="replace the files if they exist "
                   "(never the --table file itself)")
    g.set_defaults(func=_generate)


def _generate(args: argparse.Namespace) -> int:
    from guidance.params import U_D
    from scenarios import imazu

    if args.suite == "trafficgen":
        from scenarios.trafficgen_suite import generate

        if not args.situations:
            raise UserError("generate trafficgen: --situations is required (trafficgen's "
                            "inputs, or a table like scenarios/dnv_inputs.csv)")
        a, b = generate(args.situations, args.out, args.own_ship, args.targets, args.seed,
                        args.design or "colreg", args.margin, args.force)
        print(f"{a}\n{b}")
        return EXIT_OK
    args.design = args.design or "thesis"
    table = imazu.read_table(args.table) if args.table else imazu.TABLE
    a, b = imazu.write(args.out, U_D if args.speed is None else args.speed, args.r,
                       table=table, design=args.design, force=args.force,
                       inputs=[args.table] if args.table else [])
    print(f"{a}\n{b}")
    return EXIT_OK


def _add_scorecard(sub: Any) -> None:
    c = sub.add_parser("scorecard", help="score finished runs side by side: one row per "
                       "run folder (per design)", description="Reads each DIR's summary.csv "
                       "and encounters.csv (docs/plugins.md, the scorecard).")
    c.add_argument("dirs", nargs="+", metavar="DIR", help="the --out of a 'shipcosim run'")
    c.add_argument("--out", metavar="FILE.csv", help="also write the table as CSV")
    c.add_argument("--force", action="store_true", help="replace FILE.csv if it exists")
    c.add_argument("--markdown", action="store_true", help="print a Markdown table")
    c.set_defaults(func=_scorecard)


def _scorecard(args: argparse.Namespace) -> int:
    from cosim.files import atomic_write
    from scenarios.scorecard import ScorecardError, format_scorecard, scorecard

    table = scorecard(args.dirs)
    if args.out:
        from pathlib import Path

        out = Path(args.out)
        if out.is_symlink() or out.is_dir():
            raise ScorecardError(f"--out {out}: is a symbolic link or a folder; give a file")
        if out.exists() and not args.force:
            raise ScorecardError(f"--out {out}: exists; pass --force to replace it")
        if not out.parent.is_dir():
            raise ScorecardError(f"--out {out}: no folder {out.parent}")
        inputs = {(Path(d) / f).resolve() for d in args.dirs
                  for f in ("summary.csv", "encounters.csv")}
        if out.resolve() in inputs:
            raise ScorecardError(f"--out {out}: is one of the runs' own files; write the "
                                 "scorecard elsewhere")
        atomic_write(out, lambda p: table.to_csv(p, index=False))
    print(format_scorecard(table, args.markdown))
    return EXIT_OK


def _add_search(sub: Any) -> None:
    s = sub.add_parser("search", help="search a case's parameters for where a design fails "
                       "(falsification, on Dask)", description="Search-based testing "
                       "(docs/search.md): an objective below 0 is a failure.")
    s.add_argument("scenarios", metavar="SCENARIOS.csv")
    s.add_argument("--case", metavar="ID", help="the case to search (one)")
    s.add_argument("--param", action="append", default=[], metavar="NAME=lo:hi",
                   help="a scenario column, <target>.<field> or <target>.tcpa / .dcpa "
                   "(repeatable)")
    s.add_argument("--objective", default="min_clearance_os",
                   help="min_clearance_os (default), min_clearance_vs, colreg or time_lost")
    s.add_argument("--threshold", type=float, metavar="S", help="time_lost: the seconds "
                   "lost that count as a failure (default 600)")
    s.add_argument("--budget", type=int, default=100, metavar="N", help="runs (default 100)")
    s.add_argument("--method", default="cem", help="cem (default), cmaes, tpe or random")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--batch", type=int, metavar="B", help="candidates run at once (default 8)")
    s.add_argument("--workers", type=int, help="embedded LocalCluster processes")
    s.add_argument("--scheduler", metavar="ADDRESS", help="use a running Dask scheduler")
    s.add_argument("--storage", metavar="URL", help="the study's database (default "
                   "sqlite:///DIR/search.db; any SQLAlchemy URL; 'memory': none)")
    s.add_argument("--study", metavar="NAME", help="the study's name in the storage")
    s.add_argument("--keep", type=int, default=5, metavar="K", help="the worst runs kept as "
                   "worst.csv and their folders (default 5)")
    s.add_argument("--compare", choices=("random",), help="also run the random baseline on "
                   "the same budget and draw it beside")
    s.add_argument("--resume", action="store_true", help="continue the study where it "
                   "stopped (the default)")
    s.add_argument("--force", action="store_true", help="start the study afresh: its earlier "
                   "runs are deleted from the storage")
    s.add_argument("--targets", metavar="FILE.csv", help="the targets file")
    s.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds to reach --scheduler")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_plugin(s)
    s.add_argument("--out", required=True, metavar="DIR")
    s.set_defaults(func=_search)


def _search(args: argparse.Namespace) -> int:
    import dataclasses

    from scenarios.search import check_search
    from scenarios.searchrun import closing_line, compare_of, run_search
    from scenarios.searchspace import SearchError
    from scenarios.sweep import check_options

    check_options(args.workers, args.timeout, scheduler=args.scheduler)
    s = check_search(args.scenarios, args.case, args.param, args.objective, args.budget,
                     args.method, args.out, args.seed, args.batch, args.storage, args.keep,
                     args.threshold, args.plugin or [], args.targets, args.study)
    if args.compare and s.method == "random":
        raise SearchError("--compare random: the search's own --method is random already "
                          "(the baseline would be the same runs again)")
    s = dataclasses.replace(s, argv=list(args.argv), force=args.force)
    t = run_search(s, args.workers, args.scheduler, not args.no_progress, args.timeout,
                   compare_of(s) if args.compare else None,
                   warn=lambda m: print(f"shipcosim: warning: {m}", file=sys.stderr))
    line, errors = closing_line(s, t, args.out)
    print(line)
    return EXIT_CASE_ERROR if errors else EXIT_OK


def _add_identify(sub: Any) -> None:
    i = sub.add_parser("identify", help="identify a ship's design model (M, D) from "
                       "manoeuvres run on it", description="Probes, surge steps, sway and "
                       "yaw multisines, a turning circle and a held-out zig-zag, current "
                       "off (docs/ports.md, Identify your ship).")
    i.add_argument("--ship", metavar="SHIP", help="the ship (default: the project's plant)")
    i.add_argument("--ports", metavar="MAP.toml", help="its port map")
    i.add_argument("--speed", type=float, default=2.0, metavar="U",
                   help="cruise speed of the manoeuvres [m/s] (default 2)")
    i.add_argument("--duration", type=float, metavar="T", help="the manoeuvres' simulated "
                   "time together [s] (default: what the probes ask for, a few dozen of the "
                   "ship's time constants; shorter for a slow ship FMU)")
    i.add_argument("--out", metavar="DIR", help="write identify.json and identify.png here")
    i.add_argument("--write", action="store_true", help="write the [design] section into "
                   "--ports (its other lines and comments kept)")
    i.set_defaults(func=_identify)


def _identify(args: argparse.Namespace) -> int:
    from scenarios.identify import (
        IdentifyError,
        check_out,
        check_result,
        design_text,
        identify,
        write_design,
        write_outputs,
    )

    if args.write and not args.ports:
        raise UserError("--write needs --ports (the port map to write [design] into)")
    if args.out:  # before the manoeuvres run, not after
        check_out(args.out)
    label = args.ship or "the project's plant"
    try:
        res = identify(args.ship, args.ports, args.speed,
                       log=lambda m: print(f"identify: {m}", file=sys.stderr),
                       duration=args.duration)
    except IdentifyError as e:
        _err(str(e))
        return EXIT_CASE_ERROR
    try:
        check_result(res)
    except IdentifyError as e:  # what was found is still worth a look: --out keeps it
        if args.out:
            write_outputs(res, args.out, label, refused=str(e))
        _err(str(e) + (f" (what was found: {args.out}/identify.json)" if args.out else ""))
        return EXIT_CASE_ERROR
    if args.out:
        write_outputs(res, args.out, label)
    old = res["ports"].design or {}  # the map identify read: its length and beam stay
    text = design_text(res, old.get("length"), old.get("beam"))
    if args.write:
        write_design(args.ports, text)
    z = res["nrmse"]
    print(text + f"# held-out zig-zag NRMSE: u {z['u']:.2%}, v {z['v']:.2%}, r {z['r']:.2%}; "
          f"condition number {res['fit'].condition:.3g}")
    return EXIT_OK


def _interrupted(e: KeyboardInterrupt) -> int:
    from scenarios.study import RunInterrupted

    name = requested() or ("SIGTERM" if str(e) == "SIGTERM" else "SIGINT")
    if isinstance(e, RunInterrupted):
        where = f" in {e.out}" if e.out is not None else ""
        if e.what == "search":
            print(f"shipcosim: interrupted by {name} after {len(e.completed)} of {e.total} runs "
                  f"of the search; search.parquet{where} lists them, its database keeps them; "
                  "rerun the same command to continue", file=sys.stderr)
        elif e.what == "outputs":
            print(f"shipcosim: interrupted by {name} while writing the search's outputs; its "
                  f"{e.total} runs are in search.parquet{where} and its database, worst/ is "
                  "as it was; rerun the same command to write the rest (the search's runs are "
                  "not run again)", file=sys.stderr)
        elif e.what == "runs":
            print(f"shipcosim: interrupted by {name} after {len(e.completed)} of {e.total} runs "
                  f"of the sweep; sweep.parquet{where} lists the complete ones; rerun the same "
                  "command to compute the rest", file=sys.stderr)
        else:
            done = ", ".join(e.completed) or "none"
            print(f"shipcosim: interrupted by {name} after {len(e.completed)} of {e.total} "
                  f"cases; completed{where}: {done}; summary.csv lists exactly these and "
                  "earlier runs' folders", file=sys.stderr)
    else:
        print(f"shipcosim: interrupted by {name}; nothing was written", file=sys.stderr)
    return EXIT_SIGTERM if name == "SIGTERM" else EXIT_SIGINT


def boundary(func: Callable[[], int]) -> int:
    """The one error boundary (``docs/outputs.md``): user errors are one line and exit 2,
    interruptions exit 130/143 after the cleanup, anything else is a bug: traceback, exit 3."""
    from fmus.build import BuildError

    try:
        return int(func())
    except (UserError, BuildError) as e:
        _err(str(e))
        return EXIT_USER_ERROR
    except KeyboardInterrupt as e:
        return _interrupted(e)
    except BrokenPipeError:  # the reader of our output went away (| head): stop quietly
        import os

        try:  # so that the interpreter's last flush finds somewhere to write
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):  # a stdout without a descriptor (io.UnsupportedOperation)
            pass
        return EXIT_SIGPIPE
    except Exception:
        traceback.print_exc()
        print("shipcosim: internal error (a bug): please report it with the traceback above",
              file=sys.stderr)
        return EXIT_BUG


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shipcosim`` console script."""
    args = parser().parse_args(argv)
    args.argv = list(argv) if argv is not None else sys.argv[1:]  # as given, for the records
    restore = install()
    try:
        return boundary(lambda: args.func(args))
    finally:
        from cosim.plant_system import remove_scratch

        remove_scratch()  # an .ssp unpacked for a run that failed or was interrupted
        restore()

if __name__ == "__main__":
    sys.exit(main())
