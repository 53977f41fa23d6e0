"""One error hierarchy (docs/errors.md): every exception class the four packages define is a
``ShipCosimError`` in one of its branches, none shadows a builtin, the code raises no bare
builtin error where one of the branches says what went wrong, and the branches keep the
builtin bases that callers catch."""

from __future__ import annotations

import ast
import builtins
import importlib
import inspect
from pathlib import Path

import pytest

from cosim.errors import RunError, ShipCosimError, UnknownNameError, UsageError, UserError

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cosim", "fmus", "guidance", "scenarios")
#: builtins the code may raise: control flow (a signal, an abstract method, an OS error it
#: re-raises for its caller to word), never "what is wrong" for a user
CONTROL = {"KeyboardInterrupt", "NotImplementedError", "AssertionError", "OSError",
           "IsADirectoryError", "FileNotFoundError", "TimeoutError",
           "AttributeError"}  # (a module's __getattr__ must raise it for an unknown name)
BUILTIN_ERRORS = {n for n, v in vars(builtins).items()
                  if isinstance(v, type) and issubclass(v, BaseException)}


def _modules() -> list[Path]:
    return sorted(p for d in PACKAGES for p in (ROOT / d).rglob("*.py"))


def _module_name(p: Path) -> str:
    return ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


def test_no_bare_builtin_error_is_raised() -> None:
    bare = []
    for p in _modules():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Raise) and node.exc is not None:
                exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
                if isinstance(exc, ast.Name) and exc.id in BUILTIN_ERRORS - CONTROL:
                    bare.append(f"{p.relative_to(ROOT)}:{node.lineno} raises {exc.id}")
    assert bare == []


def test_every_error_class_is_in_the_hierarchy_and_shadows_no_builtin() -> None:
    seen = []
    for p in _modules():
        mod = importlib.import_module(_module_name(p))
        for name, obj in vars(mod).items():
            # (an interruption is a KeyboardInterrupt: no ``except Exception`` may catch it)
            if (inspect.isclass(obj) and issubclass(obj, Exception)
                    and obj.__module__ == mod.__name__):
                seen.append(name)
                assert issubclass(obj, ShipCosimError), f"{mod.__name__}.{name}"
                assert name not in vars(builtins), f"{mod.__name__}.{name} shadows a builtin"
    # the branches and the errors users catch most are among them
    assert {"UserError", "RunError", "UsageError", "SimulationError", "FMUError",
            "SlaveError", "WiringError", "ScenarioError", "BarrierError"} <= set(seen)


@pytest.mark.parametrize("cls, builtin", [(UserError, ValueError), (RunError, RuntimeError),
                                          (UsageError, RuntimeError),
                                          (UnknownNameError, KeyError)])
def test_each_branch_is_still_the_builtin_callers_catch(cls: type, builtin: type) -> None:
    assert issubclass(cls, ShipCosimError) and issubclass(cls, builtin)


def test_the_errors_of_a_run_are_run_errors_and_bad_input_is_a_user_error() -> None:
    from cosim.execution import SimulationError
    from cosim.fmu import FMUError
    from cosim.slave import SlaveError, SlaveStateError
    from cosim.system import AlgebraicLoopError, WiringError
    from guidance.barriers import BarrierError, log_barrier
    from guidance.path import Path as GPath
    from guidance.qp import SolverError

    for cls in (SimulationError, FMUError, SlaveError, BarrierError, SolverError):
        assert issubclass(cls, RunError) and not issubclass(cls, UserError), cls
    assert issubclass(SlaveStateError, UsageError)
    assert issubclass(AlgebraicLoopError, WiringError) and issubclass(WiringError, UserError)
    with pytest.raises(BarrierError, match=r"^log barrier undefined at d = 0\.0 "):
        log_barrier(0.0, 10.0)
    with pytest.raises(UserError, match=r"^path start \(1\.0, 2\.0\) and end "):
        GPath((1.0, 2.0), (1.0, 2.0))


def test_an_unknown_name_reads_as_its_message_not_as_a_quoted_key() -> None:
    from cosim.slave import PythonSlave, Variable

    class One(PythonSlave):
        def __init__(self) -> None:
            super().__init__("one", [Variable("x", "output", "m", 0.0)])

        def _do_step(self, t: float, h: float) -> None:
            pass

    with pytest.raises(UnknownNameError) as e:
        One().variable("y")
    assert str(e.value) == "slave 'one' has no variable 'y'; it has x"


def test_every_document_the_code_cites_is_in_the_clone() -> None:
    import re

    cited = set()
    for p in [*_modules(), *(ROOT / "docs").glob("*.md"), ROOT / "README.md"]:
        cited |= set(re.findall(r"\bdocs/([a-z_]+\.md)\b", p.read_text(encoding="utf-8")))
    assert "errors.md" in cited
    assert sorted(c for c in cited if not (ROOT / "docs" / c).is_file()) == []
