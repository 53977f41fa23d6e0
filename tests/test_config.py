"""One typed case configuration (issue 10): the parser, the constructors' checks and the
documentation table all come from the typed fields; the layers import in one direction."""

from __future__ import annotations

import ast
import math
import sys
from pathlib import Path

import pytest

from cosim.params import ParamError, check, specs, why
from guidance.params import TrackingParams, VSParams
from scenarios.cli import main
from scenarios.config import COLUMNS, markdown_table

ROOT = Path(__file__).resolve().parent.parent
HEADER = "id,vessel,barrier,nominal,start_x,start_y,end_x,end_y,obstacle_x,obstacle_y,obstacle_r,dt"
ROWS = {"particle": "a,particle,cbf,tanh_return,0,0,2500,0,1000,0,100,0.1",
        "synergistic": "a,unicycle,synergistic,los,0,0,2500,0,1000,0,100,0.1",
        "modified": "a,unicycle,modified_obstacle,los,0,0,2500,0,1000,0,100,0.1",
        "potential": "a,potential,log_barrier,gradient,2500,0,0,0,1000,0,100,0.01"}


def test_the_doc_table_is_the_configuration() -> None:
    text = (ROOT / "docs" / "scenarios.md").read_text()
    inside = text.split("<!-- columns:begin -->\n")[1].split("<!-- columns:end -->")[0]
    assert inside == markdown_table()
    # every column the parser knows is in the table, and nothing else
    rows = [ln.split("`")[1] for ln in inside.splitlines()[2:]]
    assert rows == list(COLUMNS)


def _outside(spec) -> list[float]:
    """Values just outside the spec's range (none for an unbounded one)."""
    out = []
    if spec.gt is not None:
        out.append(spec.gt)
    if spec.ge is not None:
        out.append(spec.ge - 1e-3)
    if spec.lt is not None:
        out.append(spec.lt)
    if spec.le is not None:
        out.append(spec.le + 1e-3)
    if spec.choices is not None and spec.kind == "int":
        out.append(max(spec.choices) + 1)
    return out


BOUNDED = [(col, x) for col, c in COLUMNS.items() for x in _outside(c.spec)]


@pytest.mark.parametrize("col, value", BOUNDED)
def test_every_bound_is_a_scenario_error_naming_the_column(
        tmp_path: Path, capsys: pytest.CaptureFixture, col: str, value: float) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(f"{HEADER},{col}\n{ROWS['synergistic']},{value!r}\n")
    assert main(["run", str(csv), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    reason = why(COLUMNS[col].spec, value)
    assert err == f"shipcosim: error: {csv}: row 2 (id a): column {col}: {value!r} {reason}"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("cls", [VSParams, TrackingParams])
def test_defaults_lie_in_their_ranges(cls: type) -> None:
    for name, default, spec in specs(cls):
        if default is not None:
            assert why(spec, default) is None, name


@pytest.mark.parametrize("build, message", [
    (lambda: _syn(k1=2.0), "k1 = 2 must be below 1.5708"),
    (lambda: _syn(lam=1.5), "lambda = 1.5 must be below 1"),
    (lambda: _syn(Delta=0.0), "vs_lookahead = 0 must be positive"),
    (lambda: _syn(initial_logic=(0, 3)), "initial_logic = 3 must be one of -1, 1"),
    (lambda: _syn(T_B=-5.0), "T_B = -5 must be positive"),
])
def test_constructors_check_against_the_same_fields(build, message: str) -> None:
    with pytest.raises(ParamError) as e:
        build()
    assert str(e.value) == message


def _syn(**kw: object) -> object:
    from guidance.path import Path as GPath
    from guidance.vessels import Obstacle, SynergisticVS

    return SynergisticVS(GPath((0, 0), (2500, 0)), [Obstacle(1000, 0, 100)], (0, 0),
                         **kw)  # type: ignore[arg-type]


def test_check_returns_the_value_and_names_the_column() -> None:
    assert check(VSParams, "lam", 0.5) == 0.5
    with pytest.raises(ParamError, match="^lambda = 0 must be positive$"):
        check(VSParams, "lam", 0.0)
    with pytest.raises(ParamError, match="^u_d = nan is not a finite number$"):
        check(VSParams, "u_d", math.nan)


def test_given_columns_reach_the_built_objects(tmp_path: Path) -> None:
    from scenarios.scenario import build, load

    csv = tmp_path / "s.csv"
    csv.write_text(f"{HEADER},k1,T_B,vs_lookahead,os_lookahead,T2_r,KI_y\n"
                   f"{ROWS['synergistic']},1.2,70,450,120,10,250\n")
    (sc,) = load(csv)
    system, vs = build(sc)
    assert (vs.k1, vs.T_B, vs.Delta) == (1.2, 70.0, 450.0)
    assert system.slaves["los"].Delta == 120.0
    ctrl = system.slaves["ctrl"].params
    assert ctrl.T2[2] == 10.0 and ctrl.K_I[1] == 250.0
    assert ctrl.T1 == (30.0, 10.0, 15.0)  # the defaults where nothing was given


# ---------------------------------------------------------------- layers
LAYERS = {
    # package: the project packages it may import
    "cosim": {"cosim"},
    "fmus": {"fmus", "cosim"},
    "guidance": {"guidance", "cosim", "fmus"},
    "scenarios": {"scenarios", "guidance", "cosim", "fmus"},
}
#: what the engine may import from outside the standard library
ENGINE_THIRD_PARTY = {"numpy", "pandas", "fmpy"}
FMUS_LEAVES = ("cosim.errors", "cosim.files", "cosim.units", "cosim.lazy")


def _imports(path: Path) -> set[str]:
    """Every module an import statement in the file names, anywhere in it (functions too)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_imports_point_down_only(package: str) -> None:
    project = set(LAYERS)
    bad = []
    for f in sorted((ROOT / package).rglob("*.py")):
        for mod in _imports(f):
            top = mod.split(".")[0]
            if top in project and top not in LAYERS[package]:
                bad.append(f"{f.relative_to(ROOT)} imports {mod}")
            # the plant's build needs the engine's leaves only: errors, files, and units
            # (its unit definitions' BaseUnit exponents; cosim.units imports cosim.errors
            # only), and the public face's loader (standard library only)
            if package == "fmus" and top == "cosim" and mod not in FMUS_LEAVES:
                bad.append(f"{f.relative_to(ROOT)} imports {mod} (fmus may use "
                           f"{', '.join(FMUS_LEAVES)} only)")
            if package == "cosim" and top not in project and top not in ENGINE_THIRD_PARTY \
                    and top not in sys.stdlib_module_names:
                bad.append(f"{f.relative_to(ROOT)} imports {mod} (the engine needs only "
                           "numpy, pandas and fmpy)")
    assert bad == []


def _cli_flags() -> set[str]:
    import argparse

    from scenarios.cli import parser

    def walk(p: argparse.ArgumentParser) -> set[str]:
        out = {o for a in p._actions for o in a.option_strings if o.startswith("--")}
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sp in a.choices.values():
                    out |= walk(sp)
        return out
    return walk(parser()) - {"--help"}


def _code_strings(path: Path) -> list[tuple[int, str]]:
    """The string literals of a module that are not docstrings, with their lines."""
    from tests.test_public import docstring_ids

    tree = ast.parse(path.read_text())
    docs = docstring_ids(tree)
    return [(n.lineno, n.value) for n in ast.walk(tree) if isinstance(n, ast.Constant)
            and isinstance(n.value, str) and id(n) not in docs]


def test_the_engine_and_the_plant_name_no_flag_or_column_of_the_study() -> None:
    """No upward tie by name either (the house issue): the code of ``cosim`` and ``fmus``
    (their docstrings aside) names no flag of the command line and no column of
    ``summary.csv`` or ``encounters.csv``, which the study layer defines; the engine's own
    result fields (``RunResult``) are its names, which the study takes."""
    import dataclasses
    import re

    from cosim.execution import RunResult
    from scenarios.encounters import ENCOUNTER_COLUMNS
    from scenarios.scenario import SUMMARY_ALL

    flags = _cli_flags()
    assert {"--out", "--ship", "--ports", "--scheduler"} <= flags
    ours = {f.name for f in dataclasses.fields(RunResult)}
    columns = {c for c in (*SUMMARY_ALL, *ENCOUNTER_COLUMNS) if "_" in c} - ours
    bad = []
    for package in ("cosim", "fmus"):
        for f in sorted((ROOT / package).rglob("*.py")):
            for line, text in _code_strings(f):
                named = {m for m in re.findall(r"--[a-z][a-z0-9-]*", text) if m in flags}
                if named or text in columns:
                    bad.append(f"{f.relative_to(ROOT)}:{line} {text[:50]!r}")
    assert bad == []


def test_the_engine_imports_alone() -> None:
    import subprocess

    code = ("import sys, cosim.execution, cosim.fmu, cosim.system, cosim.algorithms, "
            "cosim.observers, cosim.params, cosim.interrupt; "
            "heavy = {'cvxpy', 'matplotlib', 'scipy', 'guidance', 'scenarios', 'fmus', 'tqdm'}; "
            "print(sorted(heavy & {m.split('.')[0] for m in sys.modules}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def _texts() -> list[Path]:
    return [*ROOT.glob("*.md"), *(ROOT / "docs").rglob("*.md"),
            *[p for d in ("cosim", "fmus", "guidance", "scenarios", "benchmarks", "tests")
              for p in (ROOT / d).rglob("*.py")]]


def test_every_section_citation_names_a_section_of_the_equations_doc() -> None:
    """Code and docs cite the repository's own equation doc as ``docs/equations.md §N`` and
    ``N`` is one of its section headings: no citation of a document the clone lacks."""
    import re

    sections = set(re.findall(r"^#+ §([0-9][a-z]?)\b", (ROOT / "docs" / "equations.md")
                              .read_text(), re.M))
    assert {"0", "1", "3a", "3d", "8"} <= sections
    bad = []
    for f in _texts():
        if f.name in ("equations.md", "test_config.py"):
            continue
        text = f.read_text()
        for m in re.finditer("§", text):
            before = re.sub(r"[\s#(]+", " ", text[max(0, m.start() - 40):m.start()]).rstrip()
            after = re.match(r"([0-9][a-z]?)", text[m.end():m.end() + 3])
            if not before.endswith("docs/equations.md") or not after \
                    or after.group(1) not in sections:
                line = text.count("\n", 0, m.start()) + 1
                bad.append(f"{f.relative_to(ROOT)}:{line}")
    assert bad == []


def test_relative_paths_in_code_and_docs_stay_inside_the_repository() -> None:
    import re

    bad = []
    for f in _texts():
        if f.parent.name == "tests":
            continue  # the hardening tests feed hostile paths on purpose
        for m in re.finditer(r"(?:\.\./)+[\w./-]*", f.read_text()):
            for base in (f.parent, ROOT):  # as a link from the file, as a path from the root
                target = (base / m.group(0)).resolve()
                if ROOT not in (target, *target.parents):
                    bad.append(f"{f.relative_to(ROOT)}: {m.group(0)}")
    assert bad == []


def test_the_type_checker_passes() -> None:
    """mypy over the four packages (configuration in pyproject.toml)."""
    import subprocess

    p = subprocess.run([sys.executable, "-m", "mypy", "--no-error-summary"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
