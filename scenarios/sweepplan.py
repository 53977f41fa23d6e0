"""A sweep's plan (``docs/sweeps.md``): its runs from ``--grid`` and ``--random`` axes (or a
``sweep.json`` definition), each value checked by the scenario format's own rules, the run
ids, and the limits a sweep is refused past before anything runs."""


from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import UserError
from cosim.files import read_regular
from scenarios.config import COLUMNS
from scenarios.scenario import (
    Scenario,
    ScenarioError,
    check_consistent,
    optional_columns,
)

#: the default of ``--max-runs``: a sweep larger than this is refused before anything is
#: planned (docs/sweeps.md)
MAX_RUNS = 10_000


#: the keys of a sweep definition (``sweep.json``); ``about`` and ``version`` are notes
DEFINITION_KEYS = ("scenarios", "cases", "grid", "random", "samples", "seed", "ship", "ports",
                   "about", "version")


#: a definition or a row file larger than this is no sweep definition [bytes]
MAX_JSON = 16 * 1024**2


# ================================================================== on the client
def read_input(path: str | Path, flag: str, what: str = "a file",
                limit: int | None = None) -> bytes:
    """An input file's bytes (a regular file only, at most ``limit`` bytes), or one line
    naming the flag and path."""
    try:
        return read_regular(path, limit)
    except FileNotFoundError:
        raise SweepError(f"{flag} {path}: no such file") from None
    except IsADirectoryError:
        raise SweepError(f"{flag} {path}: is a directory, not {what}") from None
    except OSError as e:
        raise SweepError(f"{flag} {path}: cannot be read ({e.strerror})") from None


class SweepError(UserError):
    """A sweep definition is invalid: names the flag, the parameter and the value."""


@dataclass(frozen=True)
class Run:
    """One run of a sweep: a case and its parameter values (as scenario cell texts)."""

    run_id: str
    scenario: Scenario
    params: tuple[tuple[str, str], ...]


def run_id(case: str, params: Iterable[tuple[str, str]]) -> str:
    """A stable hash of the case and its parameter values (16 hex digits)."""
    text = json.dumps([case, sorted(params)], separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ================================================================== the definition
def parse_grid(specs: Sequence[str]) -> dict[str, list[str]]:
    """``["T_B=25,50", ...]`` -> ``{"T_B": ["25", "50"]}``; names are checked by :func:`plan`."""
    out: dict[str, list[str]] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        name = name.strip()
        vals = [v.strip() for v in values.split(",")]
        if not sep or not name or not values.strip() or any(not v for v in vals):
            raise SweepError(f"--grid {spec!r}: write NAME=v1,v2,... (e.g. T_B=25,50,100)")
        if name in out:
            raise SweepError(f"--grid {name}: given twice")
        out[name] = vals
    return out


def parse_range(spec: str, flag: str, example: str, error: type[UserError],
                name: str = r"[A-Za-z0-9_:]+") -> tuple[str, float, float]:
    """``"NAME=lo:hi"`` -> ``(NAME, lo, hi)``, two finite numbers; else one ``error`` naming
    ``flag`` and the spec (``sweep --random``, ``search --param``)."""
    m = re.fullmatch(rf"\s*({name})\s*=\s*([^:]+):([^:]+)\s*", spec)
    if not m:
        raise error(f"{flag} {spec!r}: write NAME=lo:hi (e.g. {example})")
    try:
        lo, hi = float(m.group(2)), float(m.group(3))
    except ValueError:
        raise error(f"{flag} {spec!r}: lo and hi must be numbers") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise error(f"{flag} {spec!r}: lo and hi must be finite")
    return m.group(1), lo, hi


def parse_random(specs: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``["current_speed=0:1.5"]`` -> ``{"current_speed": (0.0, 1.5)}``."""
    out: dict[str, tuple[float, float]] = {}
    for spec in specs:
        name, lo, hi = parse_range(spec, "--random", "current_speed=0:1.5", SweepError)
        if lo > hi:
            raise SweepError(f"--random {name}: lo = {lo:g} is above hi = {hi:g}")
        if name in out:
            raise SweepError(f"--random {name}: given twice")
        out[name] = (lo, hi)
    return out


def size(n_cases: int, grid: dict[str, list[str]], rand: dict[str, tuple[float, float]],
         samples: int) -> int:
    """How many runs a sweep has: the cases times the grid's product times the samples."""
    n = n_cases * math.prod(len(v) for v in grid.values())
    return n * samples if rand else n


def _points(grid: dict[str, list[str]], rand: dict[str, tuple[float, float]], samples: int,
            seed: int) -> list[dict[str, str]]:
    names = list(grid)
    combos = [dict(zip(names, vals)) for vals in itertools.product(*grid.values())] or [{}]
    if not rand:
        return combos
    rng = np.random.default_rng(seed)
    draws = [{n: repr(float(rng.uniform(lo, hi))) for n, (lo, hi) in sorted(rand.items())}
             for _ in range(samples)]
    return [c | d for c in combos for d in draws]


def check_counts(samples: int, seed: int, rand: Mapping[str, object]) -> None:
    """``--samples`` and ``--seed`` as numbers a sweep can use (one line naming the flag)."""
    for flag, v in (("--samples", samples), ("--seed", seed)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
            raise SweepError(f"{flag} {v!r}: must be a whole number >= 0")
    if seed >= 2**63:
        raise SweepError(f"--seed {seed}: must be below 2**63")
    if rand and samples < 1:
        raise SweepError(f"--samples {samples}: must be at least 1 with --random")
    if samples and not rand:
        raise SweepError(f"--samples {samples}: draws points for --random axes, and there is "
                         "none (add --random NAME=lo:hi, or leave --samples out)")


def plan(scenarios: Sequence[Scenario], grid: dict[str, list[str]],
         rand: dict[str, tuple[float, float]], samples: int = 0, seed: int = 0,
         max_runs: int = MAX_RUNS) -> list[Run]:
    """Every run of the sweep, each value checked like a scenario cell (an error names the
    flag, the parameter, the value and the case); more than ``max_runs`` runs are refused
    before any is made."""
    for flag, names in (("--grid", grid), ("--random", rand)):
        for n in names:
            if n not in COLUMNS:
                raise SweepError(f"{flag} {n}: unknown parameter (the optional scenario "
                                 f"columns: {', '.join(COLUMNS)})")
            if COLUMNS[n].spec.kind == "path":
                raise SweepError(f"{flag} {n}: a path is not a sweep parameter")
    if set(grid) & set(rand):
        raise SweepError(f"--grid and --random both set {sorted(set(grid) & set(rand))[0]}")
    check_counts(samples, seed, rand)
    total = size(len(scenarios), grid, rand, samples)
    if total > max_runs:
        axes = " x ".join([f"{len(scenarios)} cases"] + [f"{len(v)} {k}" for k, v in
                                                          grid.items()]
                          + ([f"{samples} samples"] if rand else []))
        raise SweepError(f"the sweep has {total:,} runs ({axes}), more than --max-runs "
                         f"{max_runs:,}; raise --max-runs or make the sweep smaller")
    runs = []
    for sc in scenarios:
        for p in _points(grid, rand, samples, seed):
            runs.append(Run(run_id(sc.id, p.items()), _apply(sc, p), tuple(sorted(p.items()))))
    return runs


def _apply(sc: Scenario, params: dict[str, str]) -> Scenario:
    """``sc`` with the optional columns ``params`` set, checked by the scenario format."""
    for name, text in params.items():
        flag = f"--grid {name}={text}" if "," not in text else f"--grid {name}"
        try:
            opts, _ = optional_columns(f"{flag} (case {sc.id})", {name: text})
        except ScenarioError as e:
            raise SweepError(str(e).replace(f"column {name}: ", "")) from None
        sc = dataclasses.replace(sc, opts={**sc.opts, **opts})
    try:
        check_consistent(f"sweep of case {sc.id}", {k: str(v) for k, v in sc.opts.items()}, sc.dt,
                    sc.opts)
    except ScenarioError as e:
        raise SweepError(str(e)) from None
    return sc


def _read_json(p: Path, flag: str, what: str) -> object:
    """The JSON value of the regular file ``p``; one line naming it otherwise."""
    data = read_input(p, flag, what, MAX_JSON)
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SweepError(f"{p}: not a UTF-8 text file ({e.reason} at byte {e.start})") from None
    except RecursionError:
        raise SweepError(f"{p}: not {what} (nested too deeply)") from None
    except ValueError as e:
        raise SweepError(f"{p}: not {what} (not JSON: {e})") from None


def _def_path(d: dict[str, Any], p: Path, key: str, required: bool = False) -> Path | None:
    v = d.get(key)
    if v is None and not required:
        return None
    if not isinstance(v, str) or not v.strip():
        what = "is missing" if v is None else f"{v!r} is not a path"
        raise SweepError(f"{p}: key {key}: {what} (a file name relative to the definition)")
    q = Path(v)
    return q if q.is_absolute() else p.parent / q


def _def_grid(grid: object, where: str) -> dict[str, list[str]]:
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: {grid!r} is not an object of NAME: [values]")
    g: dict[str, list[str]] = {}
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise SweepError(f"{where}: {k}: {v!r} is not a list of values (write "
                             f'"{k}": ["25", "50"])')
        vals = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, str | int | float) or (
                    isinstance(x, str) and not x.strip()):
                raise SweepError(f"{where}: {k}: {x!r} is not a value")
            vals.append(x.strip() if isinstance(x, str) else repr(x))
        g[k] = vals
    return g


def _def_random(rand: object, where: str) -> dict[str, tuple[float, float]]:
    if not isinstance(rand, dict):
        raise SweepError(f"{where}: {rand!r} is not an object of NAME: [lo, hi]")
    r: dict[str, tuple[float, float]] = {}
    for k, v in rand.items():
        if (not isinstance(v, list) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, int | float) for x in v)):
            raise SweepError(f"{where}: {k}: {v!r} is not [lo, hi] (two numbers)")
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise SweepError(f"{where}: {k}: {v!r}: lo and hi must be finite")
        if lo > hi:
            raise SweepError(f"{where}: {k}: lo = {lo:g} is above hi = {hi:g}")
        r[k] = (lo, hi)
    return r


def from_definition(path: str | Path) -> dict[str, Any]:
    """The keyword arguments of :func:`sweep` from a definition file (``sweep.json`` format,
    docs/sweeps.md; ``scenarios``, ``ship`` and ``ports`` relative to the file).  Every key
    is checked: one line names the file, the key and what is wrong."""
    p = Path(path)
    d = _read_json(p, "--from", "a sweep definition")
    if not isinstance(d, dict):
        raise SweepError(f"{p}: not a sweep definition (the root is a JSON "
                         f"{_json_kind(d)}, not an object)")
    for k in d:
        if k not in DEFINITION_KEYS:
            raise SweepError(f"{p}: unknown key {k!r} (keys: {', '.join(DEFINITION_KEYS)})")
    cases = d.get("cases")
    if cases is not None and (not isinstance(cases, list)
                              or not all(isinstance(c, str) and c for c in cases)):
        raise SweepError(f"{p}: key cases: {cases!r} is not a list of case ids")
    counts = {}
    for k in ("samples", "seed"):
        v = d.get(k, 0)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise SweepError(f"{p}: key {k}: {v!r} is not a whole number >= 0")
        counts[k] = v
    return {"path": _def_path(d, p, "scenarios", True), "cases": cases or None,
            "grid": _def_grid(d.get("grid", {}), f"{p}: key grid"),
            "random": _def_random(d.get("random", {}), f"{p}: key random"),
            "samples": counts["samples"], "seed": counts["seed"],
            "ship": _def_path(d, p, "ship"), "ports": _def_path(d, p, "ports")}


def _json_kind(v: object) -> str:
    return {list: "array", str: "string", int: "number", float: "number", bool: "boolean",
            type(None): "null"}.get(type(v), type(v).__name__)
