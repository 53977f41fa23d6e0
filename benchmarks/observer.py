"""What the velocity observer of a pose-only ship does (docs/ports.md, "Velocity estimated
from the pose"; docs/equations.md §16), side by side in one process:

1. *Estimates*: case 7.6.1 of ``scenarios/thesis.csv`` without current runs on the project's
   plant (which reports its velocity: the truth); its pose, with white noise of 0, 1 and
   10 cm added (and a hundredth of that in radians), goes through the backward difference
   and the Kalman filter (its ``pose_noise`` set to the noise, the default acceleration
   noise; with and without ``use_design``, the design model being the plant's mass and
   linear damping): the RMS error of u, v, r against the truth.
2. *Closed loop*: a case on a ship FMU whose position sensor has 2 cm of noise
   (``tests/data/noisyship.py``, built here with PythonFMU), run with each observer: the
   tracking errors and the total variation of each force (how much the controller chatters).

Run: ``python benchmarks/observer.py``.
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the noisy ship and its case live with the tests


def estimates() -> None:
    from fmus import model
    from guidance.adapters import velocity_from_pose
    from guidance.observer import ObserverSpec, PoseKalman
    from scenarios.scenario import load, run_scenario

    sc = [s for s in load(ROOT / "scenarios" / "thesis.csv") if s.id == "7.6.1"][0]
    df = run_scenario(replace(sc, opts=sc.opts | {"current_speed": 0.0})).df
    p = model.defaults()
    design = {"M": (p["m"] + p["a11"], p["m"] + p["a22"], p["Iz"] + p["a33"]),
              "D": (p["d11"], p["d22"], p["d33"])}
    t = df.index.to_numpy()
    h = float(t[1] - t[0])
    true = df[["os_u", "os_v", "os_r"]].to_numpy()[1:]
    pose = df[["os_x", "os_y", "os_psi"]].to_numpy()
    tau = df[["tau_X_applied", "tau_Y_applied", "tau_N_applied"]].to_numpy()
    rng = np.random.default_rng(1)
    print("1. RMS error of the velocity estimate, case 7.6.1 on the project's plant "
          f"({len(t)} steps of {h:g} s)")
    print(f"{'pose noise':>10}  {'observer':<22} {'u [m/s]':>10} {'v [m/s]':>10} "
          f"{'r [rad/s]':>10}")
    for sd in (0.0, 0.01, 0.1):
        meas = pose + rng.normal(size=pose.shape) * np.array([sd, sd, sd / 100])
        rows = {"backward": np.array([velocity_from_pose(meas[k - 1], meas[k], h)
                                      for k in range(1, len(t))])}
        for use in (False, True):
            ps = max(sd, 1e-4)
            kf = PoseKalman(ObserverSpec("kalman", (ps, ps, ps / 100), use_design=use), design)
            kf.reset(meas[0], true[0])
            rows["kalman" + (" + design" if use else "")] = np.array(
                [kf.update(meas[k], tau[k - 1], h) for k in range(1, len(t))])
        for name, est in rows.items():
            e = np.sqrt(((est - true) ** 2).mean(axis=0))
            print(f"{sd * 100:>8g} cm  {name:<22} {e[0]:10.2e} {e[1]:10.2e} {e[2]:10.2e}")


def closed_loop() -> None:
    from pythonfmu.builder import FmuBuilder

    from scenarios.cli import main
    from tests.test_observer import CASE, PORTS

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        fmu = FmuBuilder.build_FMU(ROOT / "tests" / "data" / "noisyship.py", dest=tmp,
                                   needsExecutionTool="false")
        (tmp / "s.csv").write_text(CASE)
        cols = ("max_abs_y_e", "rms_y_e", "tv_tau_X", "tv_tau_Y", "tv_tau_N",
                "min_clearance_os")
        rows = {}
        for kind in ("backward", "kalman"):
            pm = tmp / f"{kind}.toml"
            pm.write_text(PORTS + f'[observer]\nkind = "{kind}"\n'
                          "pose_noise = [0.02, 0.02, 2e-4]\n")
            out = tmp / kind
            with contextlib.redirect_stdout(io.StringIO()):  # the run's own table
                code = main(["run", str(tmp / "s.csv"), "--ship", str(fmu), "--ports", str(pm),
                             "--out", str(out), "--no-progress", "--outputs", "parquet"])
            assert code == 0
            rows[kind] = pd.read_csv(out / "summary.csv").iloc[0]
        print("\n2. Closed loop on a ship with 2 cm of position noise (900 s past an obstacle)")
        print(f"{'':<18}" + "".join(f"{c:>17}" for c in cols))
        for kind, r in rows.items():
            print(f"{kind:<18}" + "".join(f"{r[c]:17.4g}" for c in cols))
        ratio = [rows["kalman"][c] / rows["backward"][c] for c in cols]
        print(f"{'kalman / backward':<18}" + "".join(f"{x:17.3g}" for x in ratio))


if __name__ == "__main__":
    estimates()
    closed_loop()
