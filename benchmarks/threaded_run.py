"""A run in a worker thread, as Dask runs a sweep's task: case 7.6.1 in the main thread, in a
thread, and in a thread beside an event loop that ticks every 5 ms (a Dask worker's
heartbeats and comms), side by side in one process, best of three.  The FMU's hot calls keep
the GIL (``cosim.fmu._gil_held``): with FMPy's own functions, which release it on every call,
the last row was 17 % slower than the first; now it is 6-11 % (what is left is the Python
slaves sharing the GIL with the loop).

Run: ``python benchmarks/threaded_run.py``.
"""

from __future__ import annotations

import asyncio
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from scenarios.scenario import load, run_scenario

CSV = Path(__file__).resolve().parent.parent / "scenarios" / "thesis.csv"


def main() -> None:
    sc = {s.id: s for s in load(CSV)}["7.6.1"]
    run_scenario(sc)  # warm: the FMU cache

    def timed() -> float:
        t = time.perf_counter()
        run_scenario(sc)
        return time.perf_counter() - t

    base = min(timed() for _ in range(3))
    with ThreadPoolExecutor(1) as ex:
        thread = min(ex.submit(timed).result() for _ in range(3))
    stop = threading.Event()

    def loop() -> None:
        async def tick() -> None:
            while not stop.is_set():
                await asyncio.sleep(0.005)

        asyncio.run(tick())

    th = threading.Thread(target=loop)
    th.start()
    try:
        with ThreadPoolExecutor(1) as ex:
            busy = min(ex.submit(timed).result() for _ in range(3))
    finally:
        stop.set()
        th.join()
    print("case 7.6.1, best of 3     s      x main")
    for name, t in (("main thread", base), ("worker thread", thread),
                    ("thread + event loop", busy)):
        print(f"  {name:22s} {t:6.3f} {t / base:8.2f}")


if __name__ == "__main__":
    main()
