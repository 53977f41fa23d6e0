"""Sweep throughput: runs per second of the serial loop and of one and two LocalCluster
workers, side by side in one process, for thesis-length runs of case 7.6.1 (a T_B grid); the
cluster is started and warmed up once (workers import the package and cache the FMU), then
each sweep is timed with and without the time series sent back.  The per-run overhead is the
1-worker time per run minus the serial time per run.

Run: ``python benchmarks/sweep.py [--runs N]`` (default 40; the bar asks for >= 20: a sweep's
fixed costs, the cluster's round trips and the table, weigh less in more).  Bar: 2 workers
>= 1.8 x serial on a 2-core machine, overhead below 5 % of a run.
"""

from __future__ import annotations

import argparse
import io
import logging
import tempfile
import time
from pathlib import Path

import dask
from dask.distributed import LocalCluster

from scenarios.scenario import load, run_scenario, select
from scenarios.sweep import WORKER_CONFIG, plan, sweep

CSV = Path(__file__).resolve().parent.parent / "scenarios" / "thesis.csv"


def _timed(address: str, values: str, timeseries: bool) -> tuple[float, float]:
    """Wall time of the sweep and the sum of the run times measured inside the workers."""
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        table = sweep(CSV, ["7.6.1"], Path(d) / "sw", grid=[f"T_B={values}"],
                      scheduler=address, timeseries=timeseries)
        return time.perf_counter() - t0, float(table["wall_s"].sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=40)
    n = ap.parse_args().runs
    values = ",".join(f"{30 + 5 * i:g}" for i in range(n))
    runs = plan(select(load(CSV), ["7.6.1"], str(CSV)), {"T_B": values.split(",")}, {})
    t0 = time.perf_counter()
    for r in runs:
        run_scenario(r.scenario)
    serial = time.perf_counter() - t0
    # the same work serially with the time series: each run's Parquet made and written, as
    # a sweep does it (made where the run ran, written by the client)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        for k, r in enumerate(runs):
            buf = io.BytesIO()
            run_scenario(r.scenario).df.to_parquet(buf, index=True, use_dictionary=False)
            (Path(d) / f"{k}.parquet").write_bytes(buf.getvalue())
        serial_ts = time.perf_counter() - t0
    rows = [("serial", serial, serial, serial_ts, serial_ts)]
    for w in (1, 2):
        with dask.config.set(WORKER_CONFIG), \
                LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                             dashboard_address=":0", silence_logs=logging.ERROR) as cl:
            _timed(cl.scheduler_address, "31", False)  # warm-up: imports, FMU cache
            rows.append((f"{w} worker{'s' if w > 1 else ''}",
                         *_timed(cl.scheduler_address, values, False),
                         *_timed(cl.scheduler_address, values, True)))
    print(f"{n} runs of case 7.6.1 (thesis length); runs per second and x serial")
    print(f"  {'':10s} {'rows only':>10s} {'x':>6s} {'+ series':>10s} {'x':>6s}")
    for name, a, _, b, _ in rows:
        print(f"  {name:10s} {n / a:10.2f} {serial / a:6.2f} {n / b:10.2f} {serial_ts / b:6.2f}")
    print("  (x: against the serial loop doing the same work; with the series it also makes and"
          " writes each run's Parquet)")
    for label, i, base in (("rows only", 1, serial), ("with the time series", 3, serial_ts)):
        per = base / n
        total = rows[1][i] / n - per
        sched = (rows[1][i] - rows[1][i + 1]) / n  # outside the runs: scheduling + transfer
        inside = rows[1][i + 1] / n - per
        print(f"  1 worker, {label}: {1000 * total:.1f} ms per run over serial "
              f"({100 * total / per:.1f} %) = scheduling + transfer {1000 * sched:.1f} ms "
              f"({100 * sched / per:.1f} %) + a run inside a worker {1000 * inside:+.1f} ms")


if __name__ == "__main__":
    main()
