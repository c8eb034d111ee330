"""Sweeps beyond one process (issue 14): the same results serially, on local workers and on a
Dask distributed cluster on loopback; the progress-bar rule."""

from __future__ import annotations

import io
import subprocess
import sys

import pytest
from juggler_bringup.analysis import basin, experiment, progress, sweeps
from juggler_bringup.systems import planar, spatial
from juggler_core.errors import ParameterError
from juggler_core.params import resolve

NOISY = resolve(spatial.PARAMS, {"basin_impacts": 6, "observation_rate": 60.0,
                                 "position_noise": 0.003, "velocity_noise": 0.03})
BOX = [(-0.1, 0.1), (-0.1, 0.1)]


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as local:
        yield local


def servo_basin(**where):
    return basin.basin("spatial", NOISY, "original", 3, "servo", 7, box=BOX, **where)


@pytest.mark.timeout(240)
def test_a_servo_basin_is_the_same_on_workers_and_on_a_cluster(cluster):
    serial = servo_basin()
    assert serial["summary"]["starts_simulated"] == 9
    # the noise differs from start to start (each start has its own seed)
    errors = [e for row in serial["final_error"] for e in row]
    assert len(set(errors)) == len(errors)
    for other in (servo_basin(workers=2), servo_basin(scheduler=cluster.scheduler_address)):
        for key in ("status", "settle", "final_error", "loss", "losses"):
            assert other[key] == serial[key], key


@pytest.mark.timeout(240)
def test_a_monte_carlo_experiment_is_the_same_on_a_cluster(cluster):
    values = resolve(planar.PARAMS)
    serial = experiment.experiment("planar", values, 25, 3, seeds=2)
    spread = serial["monte_carlo"]["modified"]["height_error_steady_rms_m"]
    assert spread["min"] < spread["max"]  # two seeds, two different noises
    assert serial["seeds"] == [3, 4]
    remote = experiment.experiment("planar", values, 25, 3, seeds=2,
                                   scheduler=cluster.scheduler_address)
    assert remote["monte_carlo"] == serial["monte_carlo"]
    assert remote["laws"] == serial["laws"]


def test_tasks_come_back_in_order():
    tasks = [(i,) for i in range(7)]
    assert sweeps.run_tasks(abs, tasks) == list(range(7))
    done = []
    sweeps.run_tasks(abs, tasks, progress=done.append)
    assert done == [1] * 7
    assert [list(r) for r in sweeps.chunks(10, 3)] == [[0, 1, 2, 3], [4, 5, 6], [7, 8, 9]]


def test_bad_sweep_options_are_refused():
    with pytest.raises(ParameterError, match="workers"):
        sweeps.check(0, None)
    with pytest.raises(ParameterError, match="workers"):
        sweeps.check(2, "tcp://127.0.0.1:8786")


@pytest.mark.timeout(60)
def test_an_unreachable_scheduler_is_one_line_and_exit_two(tmp_path):
    done = subprocess.run([sys.executable, "-m", "juggler_bringup.cli", "basin", "spatial",
                           "--tracking", "servo", "--grid", "2", "--range=-0.1:0.1,-0.1:0.1",
                           "--scheduler", "tcp://127.0.0.1:9", "--set", "basin_impacts=3",
                           "--out", str(tmp_path / "b.png")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "scheduler" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bars_only_on_a_terminal_and_never_with_json():
    assert progress.wanted(False, Terminal())
    assert not progress.wanted(True, Terminal())
    assert not progress.wanted(False, io.StringIO())
    quiet = progress.Progress(10, "work", "item", enabled=False)
    assert quiet.callback is None
    quiet.update(3)
    quiet.close()
    drawn = progress.Progress(10, "work", "item", enabled=True)
    assert drawn.callback is not None
    drawn.update(10)
    drawn.close()
