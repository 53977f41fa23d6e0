"""A ship's actuator limits in its port map (``[limits]``, docs/ports.md): read and checked
one line per problem, carried into the run (``Result.ship_limits``), drawn against the forces
and their rates in ``forces.png``, and given to the ship-level filter of another ship."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from guidance.ports import DEFAULT_PORTS, PortMap, PortMapError
from tests.test_hardening import one_error_line, run_cli
from tests.test_identify import APPLIED, CASE

LIMITS = "[limits]\nN_max = 5e6\nN_rate_max = 20000.0\nY_rate_max = 3e4\n"
BASE = {"forces": {"X": "a", "Y": "b", "N": "c"}, "pose": {"x": "x", "y": "y", "psi": "p"}}


def test_the_limits_are_read_as_given() -> None:
    pm = PortMap.from_dict(BASE | {"limits": {"X_max": 2e7, "N_rate_max": 286000}})
    assert pm.limits == {"X_max": 2e7, "N_rate_max": 286000.0}
    assert PortMap.from_dict(BASE).limits is None


@pytest.mark.parametrize(("limits", "message"), [
    ({"X_max": -1.0}, "[limits] X_max = -1.0: a number > 0 in N"),
    ({"N_rate_max": "fast"}, "[limits] N_rate_max = 'fast': a number > 0 in N.m/s"),
    ({"Y_rate_max": float("nan")}, "[limits] Y_rate_max = nan: a number > 0 in N/s"),
    ({"X_max": True}, "[limits] X_max = True: a number > 0 in N"),
    ({"Z_max": 1.0}, "[limits] unknown key 'Z_max' (keys: X_max, Y_max, N_max, X_rate_max, "
                     "Y_rate_max, N_rate_max)"),
    (5, "[limits] must be a table (keys: X_max, Y_max, N_max, X_rate_max, Y_rate_max, "
        "N_rate_max)"),
])
def test_a_bad_limit_is_one_line_naming_the_map_and_key(limits: object, message: str) -> None:
    with pytest.raises(PortMapError) as e:
        PortMap.from_dict(BASE | {"limits": limits}, "ship.toml")
    assert str(e.value) == f"ship.toml: {message}"


def test_a_bad_limit_stops_the_run_before_it_starts(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    from fmus.build import cached_fmu

    pm = tmp_path / "ship.toml"
    pm.write_text(DEFAULT_PORTS.read_text() + "[limits]\nX_max = 0\n")
    (tmp_path / "s.csv").write_text(CASE)
    code, _, err = run_cli(capsys, "run", str(tmp_path / "s.csv"), "--ship", str(cached_fmu()),
                           "--ports", str(pm), "--out", str(tmp_path / "o"), "--no-progress")
    assert code == 2
    assert one_error_line(err) == f"{pm}: [limits] X_max = 0: a number > 0 in N"
    assert not (tmp_path / "o").exists()


def _run(tmp: Path, capsys: pytest.CaptureFixture, extra: str, name: str) -> Path:
    """The project's FMU as another ship through its port map plus ``extra`` under a yaw
    rate limit its own parameter enforces, for 30 s on a path east while the ship starts
    heading north (it has to turn)."""
    from fmus.build import cached_fmu

    pm = tmp / f"{name}.toml"
    pm.write_text(DEFAULT_PORTS.read_text() + "[start]\nN_rate_max = 20000.0\n" + APPLIED + extra)
    (tmp / f"{name}.csv").write_text(CASE.replace("0,0,2500,0,1000,0,", "0,0,0,2500,0,1000,")
                                     .replace(",600,", ",30,"))
    out = tmp / name
    code, _, err = run_cli(capsys, "run", str(tmp / f"{name}.csv"), "--ship", str(cached_fmu()),
                           "--ports", str(pm), "--out", str(out), "--no-progress",
                           "--outputs", "parquet,figures")
    assert code == 0, err
    return out / "a"


def test_the_limits_are_drawn_with_the_forces_and_their_rates(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """With rate limits in ``[limits]``, ``forces.png`` has three more panels, the rates of the
    requested and applied forces against them; the ship's applied yaw moment keeps to the rate
    its own parameter enforces, which is what the panel shows against the line."""
    from PIL import Image

    bare = _run(tmp_path, capsys, "", "bare")
    ruled = _run(tmp_path, capsys, LIMITS, "ruled")
    h_bare = Image.open(bare / "figures" / "forces.png").size[1]
    h_ruled = Image.open(ruled / "figures" / "forces.png").size[1]
    assert h_ruled / h_bare == pytest.approx(13.5 / 7.7, rel=0.02)
    import pandas as pd

    ts = pd.read_parquet(ruled / "timeseries.parquet")
    rate = np.abs(np.diff(ts["tau_N_applied"].to_numpy()[:-1])) / 0.1
    assert rate.max() <= 20000.0 * (1 + 1e-9) < np.abs(np.diff(ts["tau_N"].to_numpy())).max() / 0.1


def test_the_run_and_the_ship_filter_take_another_ships_limits(tmp_path: Path) -> None:
    """``Result.ship_limits`` and the ship-level filter's limits are the port map's for
    another ship (the project's plant columns stay its own: set ones only)."""
    from fmus.build import cached_fmu
    from scenarios.scenario import load, ship_filter, ship_limits

    pm = tmp_path / "ship.toml"
    pm.write_text(DEFAULT_PORTS.read_text() + LIMITS)
    (tmp_path / "s.csv").write_text(
        CASE.replace("current_speed\n", "current_speed,ship_filter,X_max\n")
        .replace(",0\n", ",0,hocbf,3e6\n"))
    (sc,) = load(tmp_path / "s.csv")
    want = {"N_max": 5e6, "N_rate_max": 20000.0, "Y_rate_max": 3e4}
    assert ship_limits(sc, cached_fmu(), pm) == want
    assert ship_limits(sc) == {"X_max": 3e6}
    own, other = ship_filter(sc), ship_filter(sc, cached_fmu(), pm)
    assert own is not None and other is not None
    assert (own.limits["X_max"], own.limits.get("N_rate_max", 0.0)) == (3e6, 0.0)
    assert (other.limits.get("X_max", 0.0), other.limits["N_rate_max"]) == (0.0, 20000.0)
