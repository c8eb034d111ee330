"""The spatial juggler closed through rendered images and the estimator (no ground truth in the
loop): rendered images → detection → triangulation → Kalman filter → mirror law → world."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_bringup.systems import closed_loop
from juggler_core.errors import ParameterError
from juggler_core.params import resolve

from juggler_bringup import systems
from juggler_core import registry


def _before_impacts(result: closed_loop.ClosedLoopResult) -> np.ndarray:
    """Indices of the last processed frame before each impact."""
    log = result.log.arrays()
    impact_times = np.array([impact.time for impact in result.run.impacts])
    indices = np.searchsorted(log["time"], impact_times) - 1
    return indices[indices >= 0]


@pytest.mark.timeout(120)
def test_juggles_60_s_through_vision_with_dropped_frames_and_clutter() -> None:
    values = resolve(closed_loop.PARAMS, {"drop_probability": 0.1, "clutter_enabled": True})
    result = closed_loop.run_closed_loop(values, "servo", "original", duration=60.0, seed=3)
    run = result.run
    assert not run.dropped, run.reason
    assert run.duration == pytest.approx(60.0, abs=0.01)
    assert len(run.impacts) >= 90
    apex = run.apex_heights()[5:]
    assert abs(apex.mean() - values["apex_height"]) < 0.01 * values["apex_height"]
    counters = result.tracker.filter.counters
    assert counters.lost == 0  # the track was kept through the whole juggle
    assert counters.impacts == len(run.impacts)
    assert result.tracker.counters.missing_images > 500  # about 10 % of 7200 images
    assert result.tracked_fraction > 0.99
    # just before each impact, the filter is more accurate than raw triangulation
    log = result.log.arrays()
    before = _before_impacts(result)
    accepted = log["outcome"][before] == "accepted"
    truth = log["truth_position"][before][accepted]
    filtered = np.linalg.norm(log["estimate_position"][before][accepted] - truth, axis=1)
    raw = np.linalg.norm(log["measurement"][before][accepted] - truth, axis=1)
    assert np.sqrt(np.mean(filtered**2)) < 0.8 * np.sqrt(np.mean(raw**2))
    assert np.sqrt(np.mean(filtered**2)) < 3e-3


@pytest.mark.timeout(60)
def test_modified_law_juggles_through_vision() -> None:
    values = resolve(closed_loop.PARAMS)
    result = closed_loop.run_closed_loop(values, "ideal", "modified", duration=15.0, seed=1)
    assert not result.run.dropped, result.run.reason
    assert len(result.run.impacts) >= 20
    assert result.tracker.filter.counters.lost == 0


def test_closed_loop_is_the_spatial_system_with_cameras_and_vision() -> None:
    assert "closed_loop" in systems.names()
    table = {spec.name: spec for spec in systems.load("closed_loop").PARAMS}
    for spec in registry.SPATIAL.params():
        if spec.name not in closed_loop.START:  # the registry's own specs, not copies
            assert table[spec.name] is spec, spec.name
    assert {"frame_rate", "pixel_sigma", "vision_latency", "estimate_timeout"} <= set(table)
    assert table["gravity"] is registry.SPATIAL.physics[0]  # the filter falls with the system's
    with pytest.raises(ParameterError, match="vision_latency"):
        closed_loop.run_closed_loop(resolve(closed_loop.PARAMS, {"vision_latency": 0.05}))
