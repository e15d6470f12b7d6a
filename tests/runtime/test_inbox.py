"""The receive pipeline both buses drive: checks before the rate limit, impairment, bounded state."""

from __future__ import annotations

import random

import pytest

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.inbox import Impairment, Inbox, OrderedLink, Rejections

T0 = 1_700_000_000.0
H1 = keys.mocap("lab", "h1")


def _pose(body: str, seq: int = 0) -> wire.Pose:
    return wire.Pose(body=body, t=T0, position=(1.0, 2.0, 0.0), seq=seq, source="sim")


def test_a_valid_sample_is_delivered_once_at_its_arrival():
    inbox = Inbox(Rejections(), expected=wire.Pose)
    (received,) = inbox.receive(H1, wire.encode(_pose("h1", 7)), T0 + 1.0, source_time=T0 + 0.5)
    assert received.message == _pose("h1", 7) and received.parsed.name == "h1"
    assert received.received_at == T0 + 1.0 and received.source_timestamp == T0 + 0.5


@pytest.mark.parametrize("payload", [b"\x00garbage", wire.encode(_pose("cf1"))], ids=["undecodable", "other-body"])
def test_a_rejected_sample_does_not_take_the_rate_limits_slot(payload):
    """Checks first, then the rate limit: a bad sample must not shut out the valid one just after it."""
    rejections = Rejections()
    inbox = Inbox(rejections, expected=wire.Pose, min_interval_s=0.05)
    assert inbox.receive(H1, payload, T0) == ()
    assert len(inbox.receive(H1, wire.encode(_pose("h1", 1)), T0 + 0.01)) == 1
    assert rejections.total == 1 and inbox.skipped == 0
    assert inbox.receive(H1, wire.encode(_pose("h1", 2)), T0 + 0.02) == ()  # the valid one's slot holds
    assert inbox.skipped == 1 and rejections.total == 1


def test_a_sample_within_the_interval_is_skipped_undecoded():
    """Decoding is most of a sample's cost: what the rate limit skips is not looked at, so not rejected."""
    rejections = Rejections()
    inbox = Inbox(rejections, expected=wire.Pose, min_interval_s=0.05)
    assert len(inbox.receive(H1, wire.encode(_pose("h1")), T0)) == 1
    assert inbox.receive(H1, b"\x00garbage", T0 + 0.01) == ()
    assert inbox.skipped == 1 and rejections.total == 0


def test_the_rate_limit_is_per_key_and_restarts_when_the_clock_steps_back():
    inbox = Inbox(Rejections(), min_interval_s=0.05)
    h2 = keys.mocap("lab", "h2")
    taken = [len(inbox.receive(key, _pose(keys.parse(key).name), T0 + k * 0.01))
             for k in range(10) for key in (H1, h2)]
    assert sum(taken) == 4 and inbox.skipped == 16  # each key at 20 Hz out of 100
    assert len(inbox.receive(H1, _pose("h1"), T0 - 10.0)) == 1  # not skipped for the next 10 s


def test_the_rate_limits_table_is_bounded_under_key_churn():
    inbox = Inbox(Rejections(), min_interval_s=1.0)
    for k in range(3 * Inbox.MAX_THROTTLED_KEYS):
        body = f"b{k}"
        assert len(inbox.receive(keys.mocap("lab", body), _pose(body), T0)) == 1
        assert len(inbox._last_taken) <= Inbox.MAX_THROTTLED_KEYS


def test_every_kind_of_bad_sample_is_counted_by_reason_and_nothing_raises():
    rejections = Rejections()
    inbox = Inbox(rejections)
    plan_key = keys.plan("lab", "cf1")
    assert inbox.receive("scaffold/lab/robot/cf1/teleport", wire.encode(_pose("cf1")), T0) == ()  # not a fleet key
    assert inbox.receive("not/a/scaffold/key", _pose("cf1"), T0) == ()
    assert inbox.receive(H1, b"", T0) == ()
    assert inbox.receive(plan_key, wire.encode(_pose("cf1")), T0) == ()  # a pose on a plan key
    assert inbox.receive(H1, _pose("h2"), T0) == ()  # an in-process message is checked against its key too
    assert rejections.snapshot() == {"key": 2, "msgpack": 1, "type": 1, "key_mismatch": 1}


def test_an_in_process_message_of_another_type_than_expected_is_refused():
    rejections = Rejections()
    inbox = Inbox(rejections, expected=wire.Plan)
    assert inbox.receive(H1, _pose("h1"), T0) == ()
    assert rejections.snapshot() == {"type": 1}


def test_impairment_holds_in_order_loses_and_duplicates_reproducibly():
    def run() -> list[tuple[float, int]]:
        inbox = Inbox(Rejections(), impairment=Impairment(delay_s=0.05, jitter_s=0.05, loss=0.2, duplicate=0.2, seed=4))
        out = []
        for seq in range(500):
            t = T0 + seq * 0.001
            for received in inbox.receive(H1, wire.encode(_pose("h1", seq)), t):
                assert received.received_at >= t
                out.append((received.received_at, received.message.seq))
        return out

    delivered = run()
    assert delivered == run()  # seeded
    assert [due for due, _ in delivered] == sorted(due for due, _ in delivered)  # never reordered
    seqs = [seq for _, seq in delivered]
    assert 330 < len(set(seqs)) < 470 and len(seqs) > len(set(seqs))


def test_an_ordered_link_after_a_clock_step_back_does_not_hold_everything_until_the_old_time():
    link = OrderedLink(0.1, 0.0, 0.0, random.Random(1))
    assert link.due(T0) == pytest.approx(T0 + 0.1)
    assert link.due(T0 - 60.0) == pytest.approx(T0 - 60.0 + 0.1)


def test_an_ideal_ordered_link_draws_nothing():
    rng = random.Random(3)
    state = rng.getstate()
    link = OrderedLink(0.0, 0.0, 0.0, rng)
    assert link.ideal and [link.due(T0 + k) for k in range(3)] == [T0, T0 + 1, T0 + 2]
    assert rng.getstate() == state
