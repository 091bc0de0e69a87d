"""When the bridge waits for PX4 (PX4's SimulatorMavlink.cpp): PX4 answers from about 1 s on and
at most once per 4000 us, echoing the triggering time_usec. A wait must always be answered."""

from __future__ import annotations

import pytest

from sitl_bridge.lockstep import LockstepPolicy


def _px4_replies(dt_us: int, n: int, period_us: int = 4000, start_us: int = 1_000_000):
    last = None
    for k in range(1, n + 1):
        t = k * dt_us
        if t >= start_us and (last is None or t - last >= period_us):
            last = t
            yield t, True
        else:
            yield t, False


@pytest.mark.parametrize("dt_us,every", [(1000, 4), (2000, 2), (4000, 1), (5000, 1)])
def test_waits_exactly_when_px4_answers(dt_us, every):
    pol = LockstepPolicy(4000)
    waits = replies = 0
    for t, answers in _px4_replies(dt_us, 3_000_000 // dt_us):
        if answers:
            replies += 1
        must = pol.must_wait(t)
        assert must <= answers                 # never waits for a reply PX4 will not send
        if answers:
            pol.on_reply(t)
            waits += must
    assert pol.started and replies == pytest.approx(2_000_000 / dt_us / every, abs=1)
    assert waits == replies - 1                # every reply after the first was waited for


def test_follows_px4_when_it_answers_at_another_phase():
    pol = LockstepPolicy(4000)
    pol.on_reply(1_003_000)                    # PX4 answered a message we did not expect
    assert not pol.must_wait(1_004_000) and not pol.must_wait(1_006_000)
    assert pol.must_wait(1_007_000)            # 4 ms after PX4's own phase
    pol.on_reply(1_006_000)                    # an older echo does not move the phase back
    pol.on_reply(1_002_000)
    assert pol.stale_replies == 1 and pol.last_reply_us == 1_006_000


def test_free_run_until_first_reply_and_restart():
    pol = LockstepPolicy(4000)
    assert not any(pol.must_wait(t) for t in range(4000, 2_000_000, 4000))
    pol.on_reply(2_000_000)
    assert pol.must_wait(2_004_000)
    pol.restart()
    assert not pol.must_wait(2_004_000)
