"""The servo loop's window for waiting on ball estimates (juggler_core.ros.polled.ArrivalWindow).

Pure: times are given, nothing is started."""

from __future__ import annotations

from juggler_core.ros.polled import ArrivalWindow

FRAME_NS = 16_666_667  # 60 Hz
MS = 1_000_000


def test_always_open_until_two_frames_were_seen():
    window = ArrivalWindow(lead_ns=2 * MS)
    assert window.is_open(0)
    window.arrived(100 * MS, 103 * MS)
    assert window.is_open(104 * MS)


def test_opens_a_lead_before_the_earliest_arrival_of_the_next_frame_and_stays_open():
    window = ArrivalWindow(lead_ns=2 * MS)
    stamp = 1_000 * MS
    for frame, delay in enumerate((3 * MS, 2_500_000, 4 * MS)):
        window.arrived(stamp + frame * FRAME_NS, stamp + frame * FRAME_NS + delay)
    last = stamp + 2 * FRAME_NS
    opens = last + FRAME_NS + 2_500_000 - 2 * MS  # the shortest delay seen, less the lead
    assert window.opens_ns == opens
    assert not window.is_open(last + 4 * MS + 1)  # just after the last arrival
    assert not window.is_open(opens - 1)
    assert window.is_open(opens) and window.is_open(opens + 10 * FRAME_NS)  # a late frame


def test_lost_frames_and_two_balls_of_one_frame_keep_the_frame_period():
    window = ArrivalWindow(lead_ns=MS)
    stamp = 5_000 * MS
    for frame in (0, 1, 3, 3, 6):  # frames 2, 4 and 5 lost; frame 3 seen for two balls
        window.arrived(stamp + frame * FRAME_NS, stamp + frame * FRAME_NS + 3 * MS)
    assert window.opens_ns == stamp + 7 * FRAME_NS + 3 * MS - MS


def test_a_stream_that_goes_back_in_time_is_learnt_again():
    window = ArrivalWindow()
    for frame in range(3):
        window.arrived(10 * FRAME_NS + frame * FRAME_NS, 10 * FRAME_NS + frame * FRAME_NS + MS)
    assert window.opens_ns is not None
    window.arrived(FRAME_NS, FRAME_NS + MS)  # a replay restarted, a clock stepped back
    assert window.opens_ns is None and window.is_open(0)
