"""Sweeps that have no closed form, serially and in parallel: the speed-up on 2 workers.

The work: a servo-tracked spatial basin (the controller sees 60 Hz frames with 3 mm, 3 cm/s
noise), 6 × 6 starts, 30 impacts each, run (1) serially, (2) on 2 local worker processes
(``--workers 2``), (3) on a Dask distributed ``LocalCluster`` of 2 single-threaded worker
processes on loopback (what ``--scheduler ADDRESS`` talks to). The results are checked to be
identical; the figures are the wall times and the speed-ups against the serial run measured
in the same run (the pool's start-up included: that is what a user waits for). The machine
has 2 cores, shared: the 1-minute load average is reported with the figures.
"""

from __future__ import annotations

import os
import time

from juggler_bringup.analysis import basin
from juggler_bringup.systems import spatial
from juggler_core.params import resolve

GRID, IMPACTS = 6, 30
BOX = [(-0.2, 0.2), (-0.2, 0.2)]


def work(**where) -> tuple[dict, float]:
    values = resolve(spatial.PARAMS, {"basin_impacts": IMPACTS, "observation_rate": 60.0,
                                      "position_noise": 0.003, "velocity_noise": 0.03})
    started = time.perf_counter()
    result = basin.basin("spatial", values, "original", GRID, "servo", 0, box=BOX, **where)
    return result, time.perf_counter() - started


def run() -> dict:
    from distributed import LocalCluster

    load = os.getloadavg()[0]
    serial, serial_s = work()
    local, local_s = work(workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        started = time.perf_counter()
        remote, _ = work(scheduler=cluster.scheduler_address)
        remote_s = time.perf_counter() - started
    same = all(serial[k] == local[k] == remote[k] for k in ("status", "settle", "final_error"))
    return {
        "starts": GRID * GRID, "impacts_per_start": IMPACTS,
        "serial_wall_s": round(serial_s, 2),
        "workers_2_wall_s": round(local_s, 2),
        "workers_2_speedup": round(serial_s / local_s, 2),
        "dask_localcluster_2_wall_s": round(remote_s, 2),
        "dask_localcluster_2_speedup": round(serial_s / remote_s, 2),
        "results_identical": same,
        "machine_load_1min_at_start": load, "machine_load_1min_at_end": os.getloadavg()[0],
    }


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<40} {value}")
