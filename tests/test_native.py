"""The compiled kernels (docs/native.md) against the readable Python reference: the same
numbers to the last bit in closed loop, the reference never bypassed silently, the steps a
kernel leaves to the reference, and a machine where the kernels cannot be built."""

from __future__ import annotations

import math
import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim import native as cosim_native
from cosim.execution import Execution
from guidance import native
from guidance.modified import ModifiedObstacleVS, SpeedUnicycleVS
from guidance.path import Path as GPath
from guidance.plant import ShipPlant
from guidance.potential import PotentialVS
from guidance.shipfilter import ShipFilter
from guidance.stops import run_alone, stop_conditions
from guidance.tracking import BacksteppingController, LOSGuidance
from guidance.vessels import VS_OUT, Obstacle, ParticleVS, SynergisticVS, UnicycleVS
from scenarios.scenario import build, load, record_of, t_end_of

ROOT = Path(__file__).resolve().parent.parent
K = native.kernels()


def test_the_kernels_build_here() -> None:
    assert K is not None, "the compiled kernels did not build on this machine"


def test_the_kernels_compile_without_a_warning(tmp_path: Path) -> None:
    """``-Wall -Wextra -Werror`` over both sources and the generated header (the runtime
    build leaves ``-Werror`` out so that a newer compiler cannot cost a user the kernels)."""
    import sysconfig

    (tmp_path / "ship_rhs.h").write_text(native.ship_rhs_header())
    for source in (native.SOURCE, cosim_native.ENGINE_SOURCE):
        proc = subprocess.run(["gcc", *native.CFLAGS, "-Werror", f"-I{tmp_path}",
                               f"-I{sysconfig.get_paths()['include']}", str(source),
                               "-o", str(tmp_path / "k.so"), "-lm"], capture_output=True,
                              text=True)
        assert proc.returncode == 0 and not proc.stderr, proc.stderr


def test_hypot_is_pythons() -> None:
    """The kernels' hypot is CPython's ``math.hypot`` bit for bit (glibc's differs in the last
    bit now and then, which would move a trajectory)."""
    assert K is not None
    rnd = random.Random(7)
    special = [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1e-300, 1e300, 1.7e308,
               math.inf, -math.inf]
    pairs = [(a, b) for a in special for b in special]
    for _ in range(200_000):
        e = 10.0 ** rnd.uniform(-12, 12)
        pairs.append((rnd.uniform(-1, 1) * e, rnd.uniform(-1, 1) * e * rnd.random()))
    bad = [(a, b) for a, b in pairs if K.hypot(a, b) != math.hypot(a, b)]
    assert not bad, bad[:5]
    assert math.isnan(K.hypot(math.nan, 1.0))


# ------------------------------------------------------------------ closed loop, bit for bit
def _run(sc, on: bool, t_end: float):
    with native.use_native(on):
        system, vs = build(sc)
        ex = Execution(system, sc.dt, record=record_of(sc, system),
                       stop=stop_conditions(vs, sc.dt))
        return ex.run(min(t_end, t_end_of(sc))).df


class _Count:
    """Counts the calls of a reference method while the kernels run."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, cls: type, name: str) -> None:
        self.n = 0
        original = getattr(cls, name)

        def counted(obj, *a):  # type: ignore[no-untyped-def]
            self.n += 1
            return original(obj, *a)
        monkeypatch.setattr(cls, name, counted)


THESIS = [s for s in load(ROOT / "scenarios" / "thesis.csv")]


@pytest.mark.parametrize("sc", THESIS, ids=[s.id for s in THESIS])
def test_thesis_cases_are_bit_identical_and_compiled(sc, monkeypatch: pytest.MonkeyPatch
                                                     ) -> None:
    """Every thesis case (past its obstacle) gives the reference's time series bit for bit,
    and with the kernels on, the reference methods of LOS, the controller, the ship filter,
    the plant adapter and the VS never run in the loop (the VS's once, at set-up)."""
    t_end = 80.0 if sc.dt < 0.05 else 650.0
    ref = _run(sc, False, t_end)
    counts = [_Count(monkeypatch, c, m) for c, m in (
        (LOSGuidance, "_publish"), (BacksteppingController, "_publish"),
        (ShipFilter, "_publish"), (ShipPlant, "_do_step"))]
    owner = next(c for c in type(build(sc)[1]).__mro__ if "_evaluate" in c.__dict__)
    vs_count = _Count(monkeypatch, owner, "_evaluate")
    fast = _run(sc, True, t_end)
    assert list(fast.columns) == list(ref.columns)
    assert np.array_equal(fast.to_numpy(), ref.to_numpy(), equal_nan=True)
    assert len(ref) > 600
    assert [c.n for c in counts] == [0, 0, 0, 0]
    assert vs_count.n <= 1


@pytest.mark.parametrize("case", ["imazu_21", "imazu_13"])
def test_imazu_targets_are_bit_identical(case: str) -> None:
    """Moving targets (inputs read in the VS's publish) through the modified-obstacle
    kernel."""
    sc = next(s for s in load(ROOT / "scenarios" / "imazu.csv") if s.id == case)
    ref, fast = _run(sc, False, 900.0), _run(sc, True, 900.0)
    assert np.array_equal(fast.to_numpy(), ref.to_numpy(), equal_nan=True)
    assert ref["vs_qp_active"].sum() > 0 or ref["vs_jumps"].max() > 0


@pytest.mark.parametrize("csv, case", [("imazu_colreg.csv", "imazu_colreg_21"),
                                       ("imazu_sbmpc.csv", "imazu_sbmpc_21")])
def test_the_variable_speed_designs_are_bit_identical(csv: str, case: str,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """The COLREG and SB-MPC designs (the variable-speed VS, a plug-in nominal): the filter's
    kernel and, for COLREG, the candidates' scores give the reference's time series bit for
    bit, and the reference filter never runs in their loop."""
    sc = next(s for s in load(ROOT / "scenarios" / csv) if s.id == case)
    ref = _run(sc, False, 1500.0)
    calls = _Count(monkeypatch, SpeedUnicycleVS, "_filter")
    fast = _run(sc, True, 1500.0)
    assert np.array_equal(fast.to_numpy(), ref.to_numpy(), equal_nan=True)
    # the speed changes (COLREG slows down) and the logic jumps; SB-MPC's QP acts too
    assert (ref["vs_U2"] != 0.0).sum() > 1000 and ref["vs_jumps"].max() > 0
    assert calls.n <= 1


def test_the_colreg_scores_are_numpys() -> None:
    """The candidates' scores of the COLREG nominal through the kernel equal numpy's, bit for
    bit, on random encounters (pass-port targets and static circles), the VS at its own speed
    (reaching each candidate's at a_max) or at each candidate's."""
    from guidance.colreg import ColregNominal

    chooser = ColregNominal(2.28, 0.5, a_max=0.01)
    rnd = random.Random(3)
    for _ in range(200):
        near = [(rnd.uniform(-2000, 2000), rnd.uniform(-2000, 2000), rnd.uniform(50, 400),
                 rnd.uniform(-4, 4), rnd.uniform(-4, 4),
                 rnd.choice(["head_on", "crossing_give_way", "static", "overtaking"]),
                 rnd.uniform(0, 3000)) for _ in range(rnd.randint(1, 4))]
        idx = np.array(sorted(rnd.sample(range(chooser.U.size), 50)), dtype=np.intp)
        q, psi = (rnd.uniform(-500, 500), rnd.uniform(-500, 500)), rnd.uniform(-3.2, 3.2)
        u = rnd.choice([None, 2.28, 0.5, rnd.uniform(0.5, 2.28)])
        z = rnd.uniform(-3.2, 3.2)
        port_of = rnd.choice([None, (math.cos(z), math.sin(z))])
        with native.use_native(False):
            ref = chooser._scores(idx, q, psi, near, u, port_of)
        fast = chooser._scores(idx, q, psi, near, u, port_of)
        assert np.array_equal(fast, ref)


def test_the_colreg_choice_is_numpys() -> None:
    """The COLREG nominal's choice through the kernel (the chunks, the held candidate with its
    hysteresis, and the least violation when nothing clears) is the numpy reference's, on
    random encounters; some of them leave no admissible candidate."""
    from guidance.colreg import ColregNominal

    chooser = ColregNominal(2.28, 0.5, a_max=0.01)
    rnd = random.Random(5)
    fallbacks = 0
    for trial in range(300):
        near = [(rnd.uniform(-1500, 1500), rnd.uniform(-1500, 1500), rnd.uniform(50, 900),
                 rnd.uniform(-4, 4), rnd.uniform(-4, 4),
                 rnd.choice(["head_on", "crossing_give_way", "static", "overtaking"]),
                 rnd.uniform(0, 3000)) for _ in range(rnd.randint(1, 5))]
        q, psi = (rnd.uniform(-300, 300), rnd.uniform(-300, 300)), rnd.uniform(-3.2, 3.2)
        held = None if trial % 3 == 0 else rnd.randrange(chooser.U.size)
        u = None if trial % 4 == 0 else rnd.uniform(0.5, 2.28)
        port_of = None if trial % 5 < 2 else (math.cos(psi + 0.3), math.sin(psi + 0.3))
        with native.use_native(False):
            ref = chooser._pick(trial % 2 == 0, held, q, psi, near, u, port_of)
            fallbacks += bool((chooser._scores(np.arange(chooser.U.size), q, psi, near, u,
                                               port_of) < 0.0).all())
        assert chooser._pick(trial % 2 == 0, held, q, psi, near, u, port_of) == ref
    assert 10 < fallbacks < 290


def _random_vs(seed: int):
    """A random VS of the kind ``seed`` picks (every kind the kernels serve, both inline
    nominals over eight seeds): one to three circles near a straight path, a start off it."""
    rnd = random.Random(seed)
    ang = rnd.uniform(-math.pi, math.pi)
    d1 = (rnd.uniform(-500, 500), rnd.uniform(-500, 500))
    d2 = (d1[0] + 2500 * math.cos(ang), d1[1] + 2500 * math.sin(ang))
    path = GPath(d1, d2)
    obs = [Obstacle(d1[0] + s * math.cos(ang) - o * math.sin(ang),
                    d1[1] + s * math.sin(ang) + o * math.cos(ang), rnd.uniform(40, 150))
           for s, o in ((rnd.uniform(400, 1800), rnd.uniform(-60, 60))
                        for _ in range(rnd.randint(1, 3)))]
    off = rnd.uniform(-30, 30)
    start = (d1[0] - off * math.sin(ang), d1[1] + off * math.cos(ang))
    kind = ("particle", "synergistic", "modified", "potential")[seed % 4]
    nominal = ("los", "heading")[seed // 4 % 2]
    if kind == "particle":
        return ParticleVS(path, obs, start)
    if kind == "synergistic":
        return SynergisticVS(path, obs, start, nominal=nominal)
    if kind == "modified":
        return ModifiedObstacleVS(path, obs, start, nominal=nominal)
    return PotentialVS(GPath(d2, d1), obs[:1], start=d2)


@pytest.mark.parametrize("seed", range(8))
def test_random_vessels_are_bit_identical(seed: int) -> None:
    """Random vessels, run alone to their stop rule, give the reference's outputs bit for
    bit (every output of the VS recorded)."""
    names = [n for n in VS_OUT.names]
    out = []
    for on in (False, True):
        vs = _random_vs(seed)
        with native.use_native(on):
            h = 0.05 if isinstance(vs, PotentialVS) else 0.1
            out.append(run_alone(vs, h, t_end=900.0 if h < 0.1 else 1500.0,
                                 record=names + ["B", "l0", "l1"]).df)
    assert out[0].shape == out[1].shape and len(out[0]) > 100
    assert np.array_equal(out[0].to_numpy(), out[1].to_numpy(), equal_nan=True)


# ------------------------------------------------------------------ steps left to the reference
def test_the_soft_1d_fallback_is_compiled_and_the_references(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A unicycle started heading into a circle it cannot turn away from in time: the 1-D QP
    is infeasible on some hundred steps; the kernel takes them through its copy of the soft
    fallback (``qp_feasible = 0``, ``qp_slack`` its violation) and the time series is the
    reference's bit for bit, the reference's evaluation running at most once (set-up)."""
    path = GPath((0.0, 0.0), (2500.0, 0.0))

    def make() -> UnicycleVS:
        return ModifiedObstacleVS(path, [Obstacle(160.0, 0.0, 100.0)], (0.0, 0.0))

    ref = run_alone(make(), 0.1, t_end=300.0, record=list(VS_OUT.names)).df
    with native.use_native(True):
        calls = _Count(monkeypatch, UnicycleVS, "_evaluate")
        fast = run_alone(make(), 0.1, t_end=300.0, record=list(VS_OUT.names)).df
    assert (ref["qp_feasible"] == 0.0).sum() > 100 and ref["qp_slack"].max() > 0.0
    assert calls.n <= 1
    assert np.array_equal(fast.to_numpy(), ref.to_numpy(), equal_nan=True)


def test_an_infeasible_ship_filter_step_is_the_references(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """The ship at speed 40 m off a circle, its forces limited to 1 N: the filter's rows
    cannot hold, the kernel declines without writing and the reference's soft 2-D fallback
    answers (``infeasible = 1``), the same outputs as the reference alone."""
    outs = []
    for on in (False, True):
        f = ShipFilter(obstacles=[(60.0, 0.0, 20.0)], limits={"X_max": 1.0, "Y_max": 1.0})
        f.setup(0.0)
        for name, x in (("X_c", 1e5), ("Y_c", 0.0), ("u", 5.0)):
            f.set(name, x)
        with native.use_native(on):
            calls = _Count(monkeypatch, ShipFilter, "_publish")
            publish, _ = f.hot_calls()
            assert publish is not None
            publish(0.0)
        outs.append((list(f.y), calls.n))
        monkeypatch.undo()
    assert outs[0][0][4] == 1.0  # infeasible
    assert outs[1] == (outs[0][0], 1)  # the kernel declined: the reference ran once


def test_a_kernel_that_declines_writes_nothing() -> None:
    """The particle kernel at an obstacle's centre returns False and leaves every list as it
    was (the reference then raises its own error)."""
    assert K is not None
    xi, U, rates = [100.0, 0.0], [1.0, 2.0], [0.1, 0.2, 0.3, 1.0]
    y = [float(i) for i in range(27)]
    before = (list(xi), list(U), list(rates), list(y))
    geom = (1.0, 1.0, 0.0, -0.0, 1.0, 0.0, 0.0, 2500.0, 0.0)
    assert K.particle_eval(geom, (2.0, 0.2, 1.0, 1.0, 0.02), xi, U, rates, [[100.0, 0.0]],
                           [[0.0, 0.0]], (50.0,), y, 0.1) is False
    assert (xi, U, rates, y) == before


# ------------------------------------------------------------------ switched off, or not buildable
def _probe(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    code = ("from cosim import native as e; from guidance import native; "
            "k = native.kernels(), e.engine(); "
            "print('kernels' if any(k) else 'reference')")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT, env=os.environ | env, timeout=120)


def test_shipcosim_native_0_runs_the_reference() -> None:
    out = _probe({"SHIPCOSIM_NATIVE": "0"})
    assert out.stdout.split() == ["reference"] and not out.stderr


def test_no_compiler_warns_once_and_runs_the_reference(tmp_path: Path) -> None:
    out = _probe({"SHIPCOSIM_CACHE": str(tmp_path / "cache"), "CC": "no-such-cc"})
    assert out.stdout.split() == ["reference"]
    lines = [ln for ln in out.stderr.splitlines() if "RuntimeWarning" in ln]
    assert len(lines) == 1
    assert ("shipcosim: the compiled kernels are not available (no C compiler 'no-such-cc'); "
            "running the Python reference (docs/native.md)") in lines[0]
