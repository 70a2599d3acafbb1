"""The rig client's heartbeat: a silent rig is dead; this process's own stall is not the rig's silence."""
from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")


def _heartbeat(period: float = 0.2):
    from ilc_drivefile.ros_rig import Heartbeat
    hb = Heartbeat()
    hb.beat(period, now=100.0)
    hb.listen(now=100.0)
    return hb


def test_a_rig_silent_for_longer_than_the_limit_is_dead_while_we_poll():
    hb = _heartbeat()
    assert hb.limit() == pytest.approx(1.0)          # 3 x 0.2 s, at least 1 s
    t = 100.0
    while t < 100.95:
        t += 0.1
        assert not hb.dead(now=t)
    assert hb.dead(now=101.05)
    assert hb.excused == 0.0


def test_statuses_keep_it_alive():
    hb = _heartbeat()
    for k in range(1, 40):
        t = 100.0 + 0.1 * k
        if k % 2 == 0:
            hb.beat(0.2, now=t)
        assert not hb.dead(now=t)


def test_our_own_stall_is_excused_and_a_dead_rig_is_still_found_after_it():
    hb = _heartbeat()
    assert not hb.dead(now=100.1)
    # the process stops for 3 s (the statuses of that time wait unread in the queue)
    assert not hb.dead(now=103.1)
    assert hb.excused == pytest.approx(2.5)
    # the queued statuses are taken: alive
    hb.beat(0.2, now=103.15)
    assert not hb.dead(now=103.2)
    # ... but a rig that really went silent is found one limit after its last status
    t = 103.2
    while t < 104.05:
        t += 0.1
        assert not hb.dead(now=t)
    assert hb.dead(now=104.25)


def test_no_verdict_before_half_a_second_of_listening():
    from ilc_drivefile.ros_rig import CLIENT_STALL_S
    hb = _heartbeat()
    hb.listen(now=110.0)                              # a wait starts long after the last status
    assert not hb.dead(now=110.0 + CLIENT_STALL_S / 2)
    assert hb.dead(now=110.0 + CLIENT_STALL_S + 0.01)
