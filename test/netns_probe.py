"""The graph's figures from inside a namespace (test/test_transport_netns.py): waits until the
sim releases a ball, listens for ``seconds`` more, prints one JSON object.

    python test/netns_probe.py SECONDS [WAIT_FOR_RELEASE_S]

Uses the launcher's own summary node (``juggler_bringup.launcher.SummaryCollector``): impacts,
apex heights, balls lost and the servo loops' figures from /diagnostics.
"""

from __future__ import annotations

import json
import sys
import time

from juggler_bringup.launcher import SummaryCollector


def main() -> int:
    seconds = float(sys.argv[1])
    wait = float(sys.argv[2]) if len(sys.argv) > 2 else 90.0
    collector = SummaryCollector(settle_impacts=8)
    deadline = time.monotonic() + wait
    released = None
    while time.monotonic() < deadline:
        world = collector.statuses.get("sim_node: world", {})
        if world.get("ball") == "flying":
            released = time.monotonic()
            break
        time.sleep(0.1)
    impacts_at_release = len(collector.apexes)
    if released is not None:
        time.sleep(seconds)
    world = dict(collector.statuses.get("sim_node: world", {}))
    collector.close()
    figures = collector.summary()
    figures.update(released=released is not None, world=world,
                   impacts_after_release=len(collector.apexes) - impacts_at_release)
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
