"""``shipcosim identify``: a ship's design model from excitation manoeuvres run on the ship
itself in co-simulation (docs/ports.md, *Identify your ship*; docs/equations.md §15).

The manoeuvres, all with the current off, in the order they run:

1. **probes**: first the ship left alone (its drift), then a force on each axis from rest,
   started small and multiplied by ten until the ship moves beyond its drift; a first-order
   fit of each response (less the drift) gives the axis' time constant and the force scale
   of everything after;
2. **surge steps** to about 0.5, 1 and 1.5 times the cruise speed ``--speed``;
3. **sway and yaw multisines** at cruise speed;
4. **a turning circle** at cruise speed;
5. **a zig-zag** at cruise speed (a yaw moment switched at +-10 degrees of heading), held out:
   the fit never sees it, and the fitted model's simulation of it gives the NRMSE.

The velocities are the ship's outputs where its port map has ``[velocity]``, else a
Savitzky–Golay differentiation of the pose (:func:`guidance.identify.body_velocity`); the
accelerations are always differentiated so.  Each record's equations then pass through one
zero-phase low-pass (:func:`guidance.identify.lowpass`, cutoff :func:`cutoff_of`), which
also smooths a force switch and the acceleration's jump alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from cosim.errors import RunError, UserError
from cosim.slave import Ports, PythonSlave

#: the communication step of the manoeuvres [s]
H = 0.1
#: a fit whose scaled condition number is above this cannot separate the parameters
MAX_CONDITION = 1e5
#: a held-out NRMSE above this is a poor model
MAX_NRMSE = 0.1
#: the low-pass filter's cutoff in corner frequencies of the ship's fastest axis
CUTOFF_FACTOR = 10.0
#: the shortest ``--duration`` [s]
MIN_DURATION = 200.0
#: the memory a simulated second of manoeuvres takes, their records and the fit's copies of
#: them [B] (measured: 225 MB more at 18,000 s more; rounded up, docs/ports.md)
BYTES_PER_S = 16_000
#: the heading of the zig-zag's switches [rad]
ZIGZAG = math.radians(10.0)

_EX_IN = Ports("input", ("psi", "rad"))
_EX_OUT = Ports("output", ("X", "N"), ("Y", "N"), ("N", "N.m"))


class IdentifyError(RunError):
    """The ship cannot be identified (it does not move, the fit is ill-conditioned, or the
    model predicts the held-out manoeuvre poorly): one line, exit 1, nothing written."""


class Excitation(PythonSlave):
    """Forces as a function of time and heading, ``program(t, psi) -> (X, Y, N)``."""

    def __init__(self, program: Callable[[float, float], tuple[float, float, float]]) -> None:
        super().__init__("excite", _EX_IN.variables() + _EX_OUT.variables())
        self.program = program

    def _publish(self, t: float) -> None:
        self.y[0], self.y[1], self.y[2] = self.program(t, self.u[0])

    def _do_step(self, t: float, h: float) -> None:
        pass


@dataclass(frozen=True)
class ShipUnderTest:
    """The ship: its FMU, port map and start values (in calm water: the current off and,
    where the map names the wave height, no waves)."""

    fmu: str
    ports: Any
    start: dict[str, float]

    def run(self, program: Callable[[float, float], tuple[float, float, float]],
            T: float) -> pd.DataFrame:
        """One manoeuvre from rest at the origin, heading north, for ``T`` seconds: ``t``,
        the pose, the plant's velocities and the forces applied over each step."""
        from pathlib import Path

        from cosim.execution import Execution, SimulationError
        from cosim.system import SystemBuilder
        from guidance.plant import ShipPlant

        plant = ShipPlant(self.fmu, self.ports, "plant",
                          self.ports.calm_start() | dict(self.start), (0.0, 0.0, 0.0))
        b = SystemBuilder()
        b.add(plant)
        b.add(Excitation(program))
        for f in ("X", "Y", "N"):
            b.connect(f"excite.{f}", f"plant.{f}")
        b.connect("plant.psi", "excite.psi")
        rec = {k: f"plant.{k}" for k in ("x", "y", "psi", "u", "v", "r")}
        rec |= {f"tau_{f}": f"excite.{f}" for f in ("X", "Y", "N")}
        if self.ports.applied:  # what the ship reports applying ([applied])
            rec |= {f"tau_{f}_applied": f"plant.{f}_applied" for f in ("X", "Y", "N")}
        try:
            df = Execution(b.build(), H, record=rec).run(T).df
        except SimulationError as e:  # a plant that stops the run: it cannot be identified
            why = " ".join(str(e.result.error or e).split())
            raise IdentifyError(f"the ship {Path(self.fmu).name} failed a manoeuvre: "
                                f"{why}") from None
        return df.reset_index()


def _ship(ship: str | None, ports: str | None) -> ShipUnderTest:
    from fmus.build import cached_fmu
    from guidance.ports import DEFAULT_PORTS, PortMap

    if ship is None:
        if ports is not None:
            raise UserError("--ports needs --ship (the project's plant has its own map)")
        return ShipUnderTest(str(cached_fmu()), PortMap.load(DEFAULT_PORTS), {"U_c": 0.0})
    return ShipUnderTest(ship, PortMap.load(ports) if ports else PortMap.load(DEFAULT_PORTS),
                         {})


# ============================================================================= manoeuvres
def _first_order(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``(y_inf, tau)`` of ``y = y_inf (1 - exp(-t/tau))`` fitted to a step response."""
    from scipy.optimize import curve_fit

    def f(tt: np.ndarray, a: float, tau: float) -> np.ndarray:
        return a * (1.0 - np.exp(-tt / tau))

    y_end = float(y[-1]) if abs(float(y[-1])) > 0 else 1e-12
    try:
        (a, tau), _ = curve_fit(f, t, y, p0=(2 * y_end, float(t[-1])),
                                bounds=([-np.inf, 1e-3], [np.inf, 1e6]), maxfev=4000)
    except RuntimeError:
        a, tau = y_end, float(t[-1])
    return float(a), float(tau)


@dataclass
class Probe:
    """One axis' response: the force, the time constant and the gain (response per force)."""

    force: float
    tau: float
    gain: float


def probe(ship: ShipUnderTest, axis: int, want: float, T: float,
          drift: pd.DataFrame | None = None) -> Probe:
    """Start at 1000 (N or N.m), times ten until the axis' velocity passes ``want`` within
    ``T`` seconds; a ship still at rest under 1e12 does not move.  ``drift`` is the ship's
    motion without force (a run of at least ``T`` seconds): the response is the motion beyond
    it (a ship that moves by itself, under a thruster offset or its own controller's start, is
    not taken to answer the first probe)."""
    col = ("u", "v", "r")[axis]
    F = 1e3
    while F <= 1e12:
        def prog(t: float, psi: float, F: float = F) -> tuple[float, float, float]:
            out = [0.0, 0.0, 0.0]
            out[axis] = F
            return out[0], out[1], out[2]

        df = ship.run(prog, T)
        y = df[col].to_numpy()
        if not np.all(np.isfinite(y)):
            raise IdentifyError(f"the ship's {col} is not finite under a {F:g} probe")
        if drift is not None:
            y = y - drift[col].to_numpy()[:len(y)]
        if abs(y[-1]) >= want:
            a, tau = _first_order(df["t"].to_numpy(), y)
            return Probe(F, tau, a / F)
        F *= 10.0
    raise IdentifyError(f"the ship does not move: its {col} stayed below {want:g} under forces "
                        f"up to 1e12 (a {('surge', 'sway', 'yaw')[axis]} probe of {T:g} s)")


def _hold(levels: list[tuple[float, tuple[float, float, float]]]
          ) -> Callable[[float, float], tuple[float, float, float]]:
    """Forces held piecewise: ``[(t_from, (X, Y, N)), ...]``."""
    def prog(t: float, psi: float) -> tuple[float, float, float]:
        out = (0.0, 0.0, 0.0)
        for t0, f in levels:
            if t >= t0:
                out = f
        return out
    return prog


@dataclass
class Plan:
    """The manoeuvres' forces and durations, scaled by the probes."""

    X_cruise: float
    Ya: float
    Na: float
    t_up: float
    t_v: float
    t_r: float
    #: every manoeuvre's length times this (``--duration``: 1 gives the lengths the probes
    #: ask for)
    scale: float = 1.0

    @classmethod
    def from_probes(cls, pu: Probe, pv: Probe, pr: Probe, speed: float,
                    duration: float | None = None) -> Plan:
        """The plan the probes give; with ``duration`` its four manoeuvres together last
        that many seconds, each shortened (or lengthened) in proportion."""
        plan = cls(speed / pu.gain, 0.1 * speed / abs(pv.gain), 0.02 / abs(pr.gain),
                   min(max(4.0 * pu.tau, 60.0), 1200.0), min(max(pv.tau, 5.0), 300.0),
                   min(max(pr.tau, 5.0), 300.0))
        if duration is None:
            return plan
        return replace(plan, scale=duration / plan.total())

    def total(self) -> float:
        """The four manoeuvres' simulated time [s]."""
        return sum(getattr(self, n)()[1] for n in ("surge", "multisine", "turn", "zigzag"))

    @property
    def _lead(self) -> float:
        """The time at cruise thrust before a manoeuvre excites sway and yaw."""
        return self.scale * self.t_up

    def surge(self) -> tuple[Callable[[float, float], tuple[float, float, float]], float]:
        lv = [(k * self._lead, (f * self.X_cruise, 0.0, 0.0))
              for k, f in enumerate((0.5, 1.0, 1.5))]
        return _hold(lv), 3.0 * self._lead

    def multisine(self) -> tuple[Callable[[float, float], tuple[float, float, float]], float]:
        T = self.scale * max(30.0 * self.t_r, 300.0)
        fv = [c / (2 * math.pi * self.t_v) for c in (0.3, 0.7, 1.5, 3.0)]
        fr = [c / (2 * math.pi * self.t_r) for c in (0.25, 0.6, 1.3, 2.7)]

        def prog(t: float, psi: float) -> tuple[float, float, float]:
            if t < self._lead:
                return self.X_cruise, 0.0, 0.0
            s = t - self._lead
            Y = 0.5 * self.Ya * sum(math.sin(2 * math.pi * f * s + 1.3 * i)
                                    for i, f in enumerate(fv))
            N = 0.5 * self.Na * sum(math.sin(2 * math.pi * f * s + 0.7 * i)
                                    for i, f in enumerate(fr))
            return self.X_cruise, Y, N
        return prog, self._lead + T

    def turn(self) -> tuple[Callable[[float, float], tuple[float, float, float]], float]:
        return (_hold([(0.0, (self.X_cruise, 0.0, 0.0)),
                       (self._lead, (self.X_cruise, 0.0, self.Na))]),
                self._lead + self.scale * max(10.0 * self.t_r, 200.0))

    def zigzag(self) -> tuple[Callable[[float, float], tuple[float, float, float]], float]:
        state = {"sign": 1.0}

        def prog(t: float, psi: float) -> tuple[float, float, float]:
            if t < self._lead:
                return self.X_cruise, 0.0, 0.0
            if psi > ZIGZAG:
                state["sign"] = -1.0
            elif psi < -ZIGZAG:
                state["sign"] = 1.0
            return self.X_cruise, 0.0, state["sign"] * self.Na
        return prog, self._lead + self.scale * max(40.0 * self.t_r, 400.0)


# =================================================================================== fit
def _signals(df: pd.DataFrame, from_pose: bool) -> dict[str, np.ndarray]:
    from guidance.identify import body_velocity, derivative

    t = df["t"].to_numpy()
    if from_pose:
        u, v, r = body_velocity(t, df["x"].to_numpy(), df["y"].to_numpy(),
                                df["psi"].to_numpy())
    else:
        u, v, r = (df[c].to_numpy() for c in ("u", "v", "r"))
    out = {"t": t, "u": u, "v": v, "r": r}
    for k in ("u", "v", "r"):
        out[f"{k}d"] = derivative(t, out[k])[1]
    for f in ("X", "Y", "N"):
        if f"tau_{f}_applied" in df:
            # the force the ship applied over [t_k, t_k+1) is reported at t_k+1
            a = df[f"tau_{f}_applied"].to_numpy()
            out[f] = np.append(a[1:], a[-1])
        else:
            out[f] = df[f"tau_{f}"].to_numpy()
    return out


def identify(ship: str | None = None, ports: str | None = None, speed: float = 2.0,
             log: Callable[[str], None] | None = None,
             duration: float | None = None) -> dict[str, Any]:
    """Probe, excite, fit and validate (module docstring): the result as ``identify.json``
    holds it, with the zig-zag's measured and predicted velocities under ``"zigzag"``.
    ``duration``: the four manoeuvres' simulated time together [s] (``--duration``; by
    default what the probes ask for)."""
    say = log or (lambda m: None)
    if not (speed > 0 and math.isfinite(speed)):
        raise UserError(f"--speed {speed!r}: must be a positive number (m/s)")
    _check_duration(duration)
    sut = _ship(ship, ports)
    from_pose = sut.ports.velocity is None
    probes, plan, raw = manoeuvres(sut, speed, duration, say)
    return {**fit_manoeuvres(raw, from_pose, cutoff_of(probes)), "plan": plan, "probes": probes,
            "from_pose": from_pose, "ports": sut.ports, "raw": raw,
            "forces": "applied" if sut.ports.applied else "commanded"}


def _check_duration(duration: float | None) -> None:
    """``--duration`` long enough to excite the ship, and short enough that its records fit
    in the memory a run may use (``run``'s default ``--max-memory``; docs/ports.md)."""
    from scenarios.study import DEFAULT_MAX_MEMORY, gib

    if duration is None:
        return
    if not duration >= MIN_DURATION:  # (nan too)
        raise UserError(f"--duration {duration!r}: must be at least {MIN_DURATION:g} s (the "
                        "four manoeuvres together)")
    if duration * BYTES_PER_S > DEFAULT_MAX_MEMORY:
        raise UserError(f"--duration {duration!r}: the manoeuvres' records would need more "
                        f"than the {gib(DEFAULT_MAX_MEMORY)} of memory a run may use (about "
                        f"{BYTES_PER_S // 1000} kB per simulated second; at most "
                        f"{DEFAULT_MAX_MEMORY // BYTES_PER_S:,} s)")


def manoeuvres(sut: ShipUnderTest, speed: float, duration: float | None,
               say: Callable[[str], None]) -> tuple[list[Probe], Plan, dict[str, pd.DataFrame]]:
    """The probes, the plan they give and each manoeuvre's recorded run (module
    docstring)."""
    drift = sut.run(lambda t, psi: (0.0, 0.0, 0.0), 120.0)  # the ship left alone
    pu = probe(sut, 0, 0.02 * speed, 120.0, drift)
    pv = probe(sut, 1, 0.005 * speed, 60.0, drift)
    pr = probe(sut, 2, 2e-3, 60.0, drift)
    plan = Plan.from_probes(pu, pv, pr, speed, duration)
    say(f"probes: surge tau {pu.tau:.3g} s, sway {pv.tau:.3g} s, yaw {pr.tau:.3g} s; "
        f"the manoeuvres {plan.total():.0f} s")
    raw = {}
    for name in ("surge", "multisine", "turn", "zigzag"):
        prog, T = getattr(plan, name)()
        raw[name] = sut.run(prog, T)
        say(f"{name}: {T:.0f} s")
    return [pu, pv, pr], plan, raw


def cutoff_of(probes: list[Probe]) -> float:
    """The low-pass filter's cutoff [Hz]: :data:`CUTOFF_FACTOR` times the corner frequency of
    the ship's fastest axis, as its probe found it (capped at a quarter of the sampling
    rate)."""
    tau = min(p.tau for p in probes)
    return min(CUTOFF_FACTOR / (2 * math.pi * tau), 0.25 / H)


def fit_manoeuvres(raw: dict[str, pd.DataFrame], from_pose: bool,
                   cutoff: float) -> dict[str, Any]:
    """The fit on the surge steps, multisines and turn, each record's equations low-pass
    filtered at ``cutoff`` Hz first (:func:`guidance.identify.lowpass`), and the fitted
    model's simulation of the held-out zig-zag with its NRMSE per velocity."""
    from guidance.identify import lowpass, nrmse, regressors, simulate, solve

    runs = {name: _signals(df, from_pose) for name, df in raw.items()}
    cols: list[list[np.ndarray]] = [[] for _ in range(6)]  # the X, Y, N rows, then forces
    for n in ("surge", "multisine", "turn"):
        g = runs[n]
        blocks, rhs, keep = lowpass(regressors(g["u"], g["v"], g["r"], g["ud"], g["vd"],
                                               g["rd"]), (g["X"], g["Y"], g["N"]), cutoff, H)
        for i, a in enumerate((*blocks, *rhs)):
            cols[i].append(a[keep])
    A = [np.concatenate(c) for c in cols]
    f = solve((A[0], A[1], A[2]), (A[3], A[4], A[5]))
    z = runs["zigzag"]
    tau = np.column_stack([z["X"], z["Y"], z["N"]])
    pred = simulate(f.theta, z["t"], tau, np.array([z["u"][0], z["v"][0], z["r"][0]]))
    scores = {k: nrmse(z[k], pred[:, i]) for i, k in enumerate(("u", "v", "r"))}
    return {"fit": f, "nrmse": scores, "zigzag": (z, pred), "cutoff_hz": cutoff,
            "durations": {n: float(runs[n]["t"][-1]) for n in runs}}


# ================================================================================ outputs
def design_text(result: dict[str, Any], length: float | None = None,
                beam: float | None = None) -> str:
    """The ``[design]`` section, ready to paste into the ship's port map."""
    M, D = result["fit"].design()
    lines = ["[design]                          # identified by shipcosim identify",
             f"M = [{', '.join(f'{v:.6g}' for v in M)}]",
             f"D = [{', '.join(f'{v:.6g}' for v in D)}]"]
    if length is not None:
        lines.append(f"length = {length:g}")
    if beam is not None:
        lines.append(f"beam = {beam:g}")
    return "\n".join(lines) + "\n"


def check_result(result: dict[str, Any]) -> None:
    """The honest limits: an ill-conditioned fit or a poor prediction of the held-out
    zig-zag is an :class:`IdentifyError`, never a written model."""
    f = result["fit"]
    if not f.condition < MAX_CONDITION:
        raise IdentifyError(f"the fit is ill-conditioned (condition number {f.condition:.3g} "
                            f"> {MAX_CONDITION:g}): the manoeuvres do not separate the "
                            "parameters; nothing written")
    M, D = f.design()
    if min(M) <= 0 or min(D) < 0:
        raise IdentifyError(f"the fit gives no physical model (M = {M}, D = {D}); nothing "
                            "written")
    z, pred = result["zigzag"]
    if not np.all(np.isfinite(pred)):
        at = float(z["t"][int(np.argmax(~np.all(np.isfinite(pred), axis=1)))] - z["t"][0])
        raise IdentifyError(f"the identified model (M = {_g(M)}, D = {_g(D)}) cannot predict "
                            f"the held-out zig-zag: its motion diverges {at:.0f} s into it; "
                            "nothing written")
    worst = max(result["nrmse"].items(), key=lambda kv: kv[1])
    if not worst[1] < MAX_NRMSE:
        raise IdentifyError(f"the model predicts the held-out zig-zag poorly ({worst[0]}: "
                            f"NRMSE {worst[1]:.1%} > {MAX_NRMSE:.0%}); nothing written")


def _g(xs: Any) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in xs) + "]"


#: what ``identify --out`` writes, in this order
OUT_FILES = ("identify.json", "manoeuvres.parquet", "identify.png")


def check_out(out: Any) -> Any:
    """Before the manoeuvres run, creating nothing: ``out`` is a writable folder or can be
    made one, and none of :data:`OUT_FILES` in it is a link, of another kind, or a file this
    command did not write (docs/ports.md, Identify your ship): theirs when ``identify.json``
    is an identification's (its ``estimates``, ``design`` and ``manoeuvres``), which is
    written first.  Returns the folder resolved."""
    import json

    from cosim.files import creatable_dir, read_regular
    from scenarios.outputs import no_links

    root = creatable_dir(out, "--out", UserError)
    if not root.is_dir():  # made only when it writes
        return root
    no_links(f"--out {out}", root, OUT_FILES, None, UserError)
    present = [root / n for n in OUT_FILES if (root / n).exists()]
    if not present:
        return root
    try:
        doc = json.loads(read_regular(root / OUT_FILES[0], 1 << 24))
        ours = isinstance(doc, dict) and {"estimates", "design", "manoeuvres"} <= doc.keys()
    except (OSError, ValueError, RecursionError):
        ours = False
    if not ours:
        raise UserError(f"--out {out}: {present[0]} exists and was not written by shipcosim "
                        "identify; move it away or choose another --out")
    return root


def write_outputs(result: dict[str, Any], out: Any, label: str,
                  refused: str | None = None) -> None:
    """``identify.json`` and ``identify.png`` in ``out``; ``refused`` is why the model was
    not accepted (then nothing goes into the port map, and these say what was found)."""
    import json
    from dataclasses import asdict
    from pathlib import Path

    from cosim.files import atomic_write, writable_dir

    root = check_out(writable_dir(out, "--out", UserError))
    f = result["fit"]
    doc = {"ship": label, "from_pose": result["from_pose"], "estimates": f.theta,
           "stderr": f.stderr, "condition": f.condition, "samples": f.samples,
           "residual_rms": dict(zip(("X", "Y", "N"), f.rms)),
           "design": {"M": f.design()[0], "D": f.design()[1]},
           "refused": refused, "forces": result.get("forces", "commanded"),
           "lowpass_hz": result.get("cutoff_hz"),
           "zigzag_nrmse": {k: v if math.isfinite(v) else None
                            for k, v in result["nrmse"].items()},
           "probes": [asdict(p) for p in result["probes"]],
           "manoeuvres": {"plan": asdict(result["plan"]), "durations_s": result["durations"],
                          "fit": ["surge", "multisine", "turn"], "held_out": "zigzag"}}
    atomic_write(root / "identify.json", lambda p: p.write_text(json.dumps(doc, indent=2)
                                                                + "\n"))
    if "raw" in result:  # every manoeuvre's time series, to look at or to fit again
        import pandas as pd

        frames = [df.assign(manoeuvre=name) for name, df in result["raw"].items()]
        atomic_write(root / "manoeuvres.parquet",
                     lambda p: pd.concat(frames, ignore_index=True).to_parquet(p, index=False))
    _figure(result, Path(root) / "identify.png", label)


def _figure(result: dict[str, Any], path: Any, label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cosim.files import atomic_write

    z, pred = result["zigzag"]
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, (k, unit) in enumerate((("u", "m/s"), ("v", "m/s"), ("r", "rad/s"))):
        axs[i].plot(z["t"], z[k], label="measured")
        axs[i].plot(z["t"], pred[:, i], "--", label="identified model")
        axs[i].set_ylabel(f"{k} [{unit}]")
        axs[i].set_title(f"{k}: NRMSE {result['nrmse'][k]:.2%}", fontsize=9)
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"{label}: held-out zig-zag, measured and predicted")
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=100))
    plt.close(fig)


def write_design(ports: str, text: str) -> None:
    """Replace the port map's ``[design]`` section with ``text`` (or append it), keeping every
    other line and comment as it is; the result is read back as a port map first."""
    import tomllib
    from pathlib import Path

    from cosim.files import atomic_write
    from guidance.ports import PortMap

    p = Path(ports)
    lines = p.read_text(encoding="utf-8").splitlines(keepends=True)
    out, skip, done = [], False, False
    for ln in lines:
        head = ln.strip()
        if head.startswith("[") and not head.startswith("[["):
            name = head.split("]")[0].strip("[ ")
            if name == "design":
                out.append(text if text.endswith("\n") else text + "\n")
                skip, done = True, True
                continue
            skip = False
        if not skip:
            out.append(ln)
    if not done:
        if out and not out[-1].endswith("\n"):
            out[-1] += "\n"
        out.append("\n" + text)
    new = "".join(out)
    PortMap.from_dict(tomllib.loads(new), str(p))  # read back before it replaces the map
    atomic_write(p, lambda q: q.write_text(new, encoding="utf-8"))
