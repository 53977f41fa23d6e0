"""OSP's dp-ship (ThMPC + OSOM) identified and run, nothing tuned by hand (docs/ports.md,
"OSP's dp-ship" and "Identify your ship"), in one process:

1. the two FMUs and their sidecars are copied from a checkout of
   ``open-simulation-platform/demo-cases`` (folder ``dp-ship``; fetched by the user, never
   part of this repository) into a work folder, beside the OSP structure and the port map
   of docs/ports.md (without its ``[design]``; its ``[limits]`` are ThMPC's thrusters');
2. ``shipcosim identify --speed 1.5 --duration 1800 --write``: its wall time and what it found;
3. ``shipcosim run`` on case 7.6.1 of ``scenarios/thesis.csv``, on the same case at
   ``u_d = 1.5`` m/s, and on its path at 1.5 m/s with the obstacle moved 900 m off it (plain
   path following): whether the ship reaches the path's end, its largest cross-track and
   along-track errors to the virtual vessel (``max_abs_y_e``, ``max_abs_x_e``), and the
   largest forces requested against what the thrusters applied.

Run: ``python benchmarks/dp_ship.py DEMO_CASES [--work DIR]`` (about 75 minutes here: ThMPC
steps at about 25 co-simulation steps per second in closed loop).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FILES = ("ThMPC.fmu", "OSOM.fmu", "ThMPC_OspModelDescription.xml",
         "OSOM_OspModelDescription.xml")
STRUCTURE = """<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <Simulators>
    <Simulator name="thmpc" source="ThMPC.fmu"/>
    <Simulator name="osom" source="OSOM.fmu"/>
  </Simulators>
  <Connections>
    <VariableGroupConnection>
      <VariableGroup simulator="thmpc" name="thrustLocalCommand"/>
      <VariableGroup simulator="osom" name="thrust"/>
    </VariableGroupConnection>
    <VariableGroupConnection>
      <VariableGroup simulator="thmpc" name="azimuthAngleCommand"/>
      <VariableGroup simulator="osom" name="azimuthAngle"/>
    </VariableGroupConnection>
  </Connections>
</OspSystemStructure>
"""  # noqa: E501
PORTS = """[forces]
X = "thmpc.refx"
Y = "thmpc.refy"
N = "thmpc.refMz"
[applied]
X = "thmpc.Fxg"
Y = "thmpc.Fyg"
N = "thmpc.Mzg"
[pose]
x = "osom.q[1]"
y = "osom.q[2]"
psi = "osom.q[3]"
[environment]
current_north = "osom.Current.vcN"
current_east = "osom.Current.vcE"
wave_height = "osom.Waves.H"
[limits]
X_max = 2e7
Y_max = 3e7
N_max = 1.44e9
X_rate_max = 4000.0
Y_rate_max = 6000.0
N_rate_max = 314000.0
[options]
feedthrough = false
"""


def shipcosim(*args: str) -> tuple[int, float]:
    """Run the CLI as a user does; its exit code and wall time."""
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "scenarios.cli", *args], cwd=ROOT)
    return p.returncode, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("demo_cases", type=Path, help="a checkout of OSP's demo-cases")
    ap.add_argument("--work", type=Path, default=None, help="the work folder (a new one)")
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="dp-ship-"))
    work.mkdir(parents=True, exist_ok=True)
    for f in FILES:
        shutil.copy(a.demo_cases / "dp-ship" / f, work / f)
    (work / "OspSystemStructure.xml").write_text(STRUCTURE)
    (work / "dp.toml").write_text(PORTS)
    rows = list(csv.DictReader(open(ROOT / "scenarios" / "thesis.csv")))
    case = next(r for r in rows if r["id"] == "7.6.1")
    with open(work / "cases.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, [*case, "u_d"])
        w.writeheader()
        w.writerow(case | {"u_d": ""})
        w.writerow(case | {"id": "7.6.1-1.5", "u_d": "1.5"})
        # path following at 1.5 m/s: the same path, its obstacle 900 m off it
        w.writerow(case | {"id": "path-1.5", "u_d": "1.5", "obstacle_x": "1250",
                           "obstacle_y": "1000"})
    ship = ["--ship", str(work / "OspSystemStructure.xml"), "--ports", str(work / "dp.toml")]
    code, wall = shipcosim("identify", *ship, "--speed", "1.5", "--duration", "1800",
                           "--out", str(work / "identify"), "--write")
    doc = json.loads((work / "identify" / "identify.json").read_text())
    print(f"identify: exit {code}, {wall / 60:.1f} min wall; M = {doc['design']['M']}, "
          f"D = {doc['design']['D']}; zig-zag NRMSE {doc['zigzag_nrmse']}; "
          f"refused: {doc['refused']}")
    if code != 0:
        return
    code, wall = shipcosim("run", str(work / "cases.csv"), *ship, "--out", str(work / "run"),
                           "--no-progress", "--outputs", "csv")
    print(f"run: exit {code}, {wall / 60:.1f} min wall")
    import pandas as pd

    for r in csv.DictReader(open(work / "run" / "summary.csv")):
        ts = pd.read_csv(work / "run" / r["id"] / "timeseries.csv")
        forces = ", ".join(
            f"|{k}| {ts[f'tau_{k}'].abs().max():.3g} requested / "
            f"{ts[f'tau_{k}_applied'].abs().max():.3g} applied" for k in ("X", "Y", "N"))
        print(f"{r['id']}: {r['stop_reason']} at {float(r['t_end']):.0f} s, max |cross-track| "
              f"{float(r['max_abs_y_e']):.2f} m, max |along-track| "
              f"{float(r['max_abs_x_e']):.2f} m; {forces}")
    print(f"(work folder {work}: figures per case, forces.png among them)")


if __name__ == "__main__":
    main()
