"""Run the benchmarks: every ``bench/bench_*.py`` module's ``run() -> dict``.

Each benchmark returns a flat mapping of figure name to number (or short string), with
units in the names (``impacts_per_s``, ``p99_jitter_ms``). Results are written as
``bench/results/<name>.json`` (with the machine and the date) and shown as a table.
Medians and ratios against a baseline measured in the same run, never single timings.

Usage: ``python bench/run.py [--out DIR] [--only NAME ...]``
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(HERE / "results"))
    parser.add_argument("--only", nargs="*", default=None, help="benchmark names (bench_NAME)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    failures = 0
    for path in sorted(HERE.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        if args.only and name not in args.only:
            continue
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        started = time.perf_counter()
        try:
            figures = module.run()
        except Exception as error:  # a failed benchmark is reported, the others still run
            figures = {"error": f"{type(error).__name__}: {error}"}
            failures += 1
        record = {
            "benchmark": name,
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                        "platform": platform.platform()},
            "wall_s": round(time.perf_counter() - started, 2),
            "results": figures,
        }
        (out / f"{name}.json").write_text(json.dumps(record, indent=2) + "\n")
        print(f"\n== {name} ({record['wall_s']} s)")
        for key, value in figures.items():
            shown = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"  {key:<48} {shown}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
