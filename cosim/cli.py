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


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``shipcosim``."""
    p = argparse.ArgumentParser(prog="shipcosim", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build-fmu", help="build the ship plant FMU from source")
    b.add_argument("--out", required=True, help="directory to write the .fmu into")
    b.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                   help="FMI version of the FMU (default 2)")
    b.set_defaults(func=_build_fmu)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shipcosim`` console script."""
    args = parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
