"""In-process servo runs through the graph's parts (the one wiring), against the code before it.

Since the one-wiring change the in-process servo runs are the graph's own parts: the controller
tick, the reference input (feed-forward from velocity differences) and the observer, a batch of
ticks at a time (juggler_bringup.servo_loop). Before it each system had a run loop of its own.
This benchmark runs the same servo juggles with the code of today and with the code of the
last commit before the change (``BASELINE``, extracted with ``git archive`` into a temporary
folder and run in a subprocess against the same installed dependencies), interleaved A B A B,
and reports simulated seconds per wall second and per CPU second of each, and their ratios
(today / before; ≥ 1: no regression). The CPU-time ratio is the figure that travels between
machines and loads (wall time on a shared machine includes the others' work).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

BASELINE = "553544e"  # the last commit before the one wiring (issue 12)
REPO = Path(__file__).resolve().parents[1]
REPEATS = 3

#: system, overrides, law, duration [s]: the README's servo figures
CASES = {
    "line": ("line", {}, "original", 60.0),
    "planar": ("planar", {}, "original", 10.0),
    "spatial": ("spatial", {"initial_position": (0.6, 0.05, 0.8)}, "original", 30.0),
    "spatial_noisy_60hz": ("spatial", {"initial_position": (0.6, 0.05, 0.8),
                                       "observation_rate": 60.0, "position_noise": 0.003,
                                       "velocity_noise": 0.03}, "original", 30.0),
}

_PROGRAM = """
import json, sys, time
from juggler_core.params import resolve
from juggler_bringup import systems
name, overrides, law, duration = json.loads(sys.argv[1])
module = systems.load(name)
values = resolve(module.PARAMS, {k: tuple(v) if isinstance(v, list) else v
                                 for k, v in overrides.items()})
started, cpu = time.perf_counter(), time.process_time()
result = module.simulate(values, "servo", law, None, duration, 0)
print(json.dumps({"rate": result.duration / (time.perf_counter() - started),
                  "cpu_rate": result.duration / (time.process_time() - cpu),
                  "impacts": len(result.impacts), "dropped": result.dropped}))
"""


def _tree(commit: str, folder: Path) -> Path | None:
    """The source tree of ``commit`` in ``folder`` (None when git or the commit is missing)."""
    archive = folder / "baseline.tar"
    done = subprocess.run(["git", "-C", str(REPO), "archive", "-o", str(archive), commit,
                           "src"], capture_output=True, text=True)
    if done.returncode != 0:
        return None
    with tarfile.open(archive) as tar:
        tar.extractall(folder / "tree", filter="data")
    return folder / "tree"


def _one(case: tuple, tree: Path | None) -> dict:
    env = dict(os.environ)
    if tree is not None:  # the old packages first on the path (the editable install after)
        env["PYTHONPATH"] = os.pathsep.join(str(p) for p in sorted((tree / "src").iterdir()))
    done = subprocess.run([sys.executable, "-c", _PROGRAM, json.dumps(case)],
                          capture_output=True, text=True, env=env, timeout=600)
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr else "failed"}
    return json.loads(done.stdout)


def run() -> dict:
    figures: dict = {"baseline_commit": BASELINE}
    with tempfile.TemporaryDirectory(prefix="bench_servo_loop_") as folder:
        tree = _tree(BASELINE, Path(folder))
        for name, case in CASES.items():
            now, before = [], []
            for _ in range(REPEATS):  # interleaved: drift of the machine hits both alike
                now.append(_one(case, None))
                if tree is not None:
                    before.append(_one(case, tree))
            rates = [r["rate"] for r in now if "rate" in r]
            figures[f"{name}_servo_sim_s_per_wall_s"] = statistics.median(rates) if rates \
                else now[0].get("error", "failed")
            figures[f"{name}_dropped"] = any(r.get("dropped", True) for r in now)
            cpu_rates = [r["cpu_rate"] for r in now if "cpu_rate" in r]
            if cpu_rates:
                figures[f"{name}_servo_sim_s_per_cpu_s"] = statistics.median(cpu_rates)
            old = [r["rate"] for r in before if "rate" in r]
            if old and rates:
                figures[f"{name}_before_sim_s_per_wall_s"] = statistics.median(old)
                figures[f"{name}_ratio_now_over_before"] = statistics.median(
                    a / b for a, b in zip(rates, old, strict=False))
            old_cpu = [r["cpu_rate"] for r in before if "cpu_rate" in r]
            if old_cpu and cpu_rates:
                figures[f"{name}_before_sim_s_per_cpu_s"] = statistics.median(old_cpu)
                figures[f"{name}_cpu_ratio_now_over_before"] = statistics.median(
                    a / b for a, b in zip(cpu_rates, old_cpu, strict=False))
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value:.6g}" if isinstance(value, float) else f"{key:<48} {value}")
