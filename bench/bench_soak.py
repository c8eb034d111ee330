"""The soak benchmark for 5 minutes: ``juggler launch spatial`` on one core, recording every
topic but the images; balls lost, periods delivered, recorder loss, each node's RSS over time.

``bench/soak.py`` is the same for an hour (run on demand, not by ``make bench``); see its
docstring for what each figure is. ``python bench/bench_soak.py [SECONDS]``.
"""

from __future__ import annotations

import json
import os
import sys

from soak import soak

DURATION_S = 300.0


def run(duration: float = DURATION_S) -> dict:
    return soak(duration)


if __name__ == "__main__":
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    json.dump(run(float(sys.argv[1]) if len(sys.argv) > 1 else DURATION_S), sys.stdout,
              indent=1)
    print()
