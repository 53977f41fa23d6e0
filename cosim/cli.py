"""The ``shipcosim`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def _build_fmu(args: argparse.Namespace) -> int:
    from fmus.build import build_fmu

    path = build_fmu(args.out, fmi_version=args.fmi_version)
    print(path)
    return 0


def _run(args: argparse.Namespace) -> int:
    from cosim.ports import PortMapError
    from cosim.study import ScenarioError, print_summary, run_file
    from guidance.tracking import GainError

    try:
        results = run_file(args.scenarios, args.case, args.out, args.ship, args.ports,
                           figures=not args.no_figures, progress=not args.no_progress)
    except (ScenarioError, PortMapError, GainError, FileNotFoundError, KeyError) as e:
        print(f"shipcosim: error: {e}", file=sys.stderr)
        return 2
    print_summary(results)
    print(f"\nresults in {args.out}/ (per case: timeseries.parquet, timeseries.csv, "
          "figures/; summary.csv)")
    return 1 if any(r.error for r in results) else 0


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``shipcosim``."""
    p = argparse.ArgumentParser(prog="shipcosim", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build-fmu", help="build the ship plant FMU from source")
    b.add_argument("--out", required=True, help="directory to write the .fmu into")
    b.add_argument("--fmi-version", type=int, choices=(1, 2, 3), default=2,
                   help="FMI version of the FMU (default 2; 1 is Co-Simulation stand-alone)")
    b.set_defaults(func=_build_fmu)
    r = sub.add_parser("run", help="run the cases of a scenario CSV and write the results")
    r.add_argument("scenarios", help="scenario CSV (docs/scenarios.md)")
    r.add_argument("--case", action="append", metavar="ID",
                   help="run only this case (repeatable; default: all)")
    r.add_argument("--out", default="results", help="output directory (default: results/)")
    r.add_argument("--ship", metavar="FMU", help="another ship plant FMU")
    r.add_argument("--ports", metavar="MAP.toml", help="port map of --ship (docs/ports.md)")
    r.add_argument("--no-figures", action="store_true", help="skip the figures")
    r.add_argument("--no-progress", action="store_true", help="no progress bars")
    r.set_defaults(func=_run)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shipcosim`` console script."""
    args = parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
