"""The simulated network: wildcards, delay, jitter that keeps order, loss, scopes, wire validation."""

from __future__ import annotations

import pytest

from scaffold_agents.eval.episode import SimClock
from scaffold_agents.eval.network import LinkModel, SimBus, SimNetwork, key_matches
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.inbox import Impairment

T0 = 1_700_000_000.0


def _pose(body: str, t: float, seq: int = 0) -> wire.Pose:
    return wire.Pose(body=body, t=t, position=(1.0, 2.0, 0.0), orientation=(0.0, 0.0, 0.0, 1.0),
                     velocity=(0.0, 0.0, 0.0), seq=seq, source="sim")


def _plan(robot: str, t: float, seq: int) -> wire.Plan:
    return wire.Plan(robot_id=robot, priority=0, seq=seq, made_at=t, committed_until=t + 0.6, times=[t],
                     positions=[[1.0, 1.0, 1.0]], velocities=[[0.0, 0.0, 0.0]], teb_m=(0.2, 0.2, 0.2),
                     body_radius_m=0.1, speed_limit_mps=0.4, goal=(2.0, 2.0, 0.0), state="nominal")


def _drain(network: SimNetwork, clock: SimClock, until: float) -> None:
    while network.next_due <= until:
        clock.t = network.next_due
        for action in network.pop_due(clock.t):
            action()


def _one_endpoint(wire_kinds: frozenset[str] = frozenset()) -> tuple[SimClock, SimNetwork, SimBus]:
    """An ideal network and the bus of its endpoint cf2, on a clock at T0."""
    clock = SimClock(T0)
    network = SimNetwork({}, seed=0, wire_kinds=wire_kinds)
    return clock, network, network.bus("cf2", clock)


def test_wildcards_match_like_zenoh():
    assert key_matches("scaffold/lab/mocap/*", "scaffold/lab/mocap/cf1")
    assert not key_matches("scaffold/lab/mocap/*", "scaffold/lab/mocap/cf1/extra")
    assert key_matches("scaffold/lab/robot/*/plan", "scaffold/lab/robot/cf2/plan")
    assert not key_matches("scaffold/lab/robot/*/plan", "scaffold/lab/robot/cf2/status")
    assert key_matches("scaffold/lab/**", "scaffold/lab/robot/cf2/status")
    assert key_matches("scaffold/lab/**", "scaffold/lab")


def test_two_delayed_hops_in_order_with_jitter():
    clock = SimClock(T0)
    link = LinkModel(0.2, 0.1)
    network = SimNetwork({"cf1": link, "cf2": link}, seed=3)
    sender, receiver = network.bus("cf1", clock), network.bus("cf2", clock)
    got = []
    receiver.subscribe(keys.plans_all("lab"), lambda r: got.append((r.received_at, r.message.seq)))
    for k in range(200):  # 10 Hz, like plans
        clock.t = T0 + 0.1 * k
        sender.publish(keys.plan("lab", "cf1"), _plan("cf1", clock.t, k))
    _drain(network, clock, T0 + 30)
    seqs = [s for _, s in got]
    assert seqs == list(range(200)), "a link never reorders"
    ages = [t - (T0 + 0.1 * s) for t, s in got]
    assert min(ages) >= 0.2 - 2 * 0.1 - 1e-9 and max(ages) <= 0.2 * 2 + 2 * 0.1 + 0.2
    # Two hops of 0.2 s on average, a little more where keeping order holds a message back.
    assert 0.38 < sum(ages) / len(ages) < 0.5
    assert len(set(round(a, 6) for a in ages)) > 50  # jitter really varies


def test_peers_scope_delays_only_plans_once():
    clock = SimClock(T0)
    link = LinkModel(0.3, 0.0)
    network = SimNetwork({"cf1": link, "cf2": link}, seed=1, scope="peers")
    receiver = network.bus("cf2", clock)
    plans, poses = [], []
    receiver.subscribe(keys.plans_all("lab"), lambda r: plans.append(r.received_at))
    receiver.subscribe(keys.mocap_all("lab"), lambda r: poses.append(r.received_at))
    network.publish("cf1", keys.plan("lab", "cf1"), _plan("cf1", T0, 1), T0)
    network.publish("lab", keys.mocap("lab", "h1"), _pose("h1", T0), T0)
    _drain(network, clock, T0 + 5)
    assert poses == [pytest.approx(T0, abs=1e-6)]
    assert plans == [pytest.approx(T0 + 0.3, abs=1e-6)]


def test_loss_drops_about_that_fraction():
    clock = SimClock(T0)
    network = SimNetwork({"cf1": LinkModel(0.0, 0.0, 0.3)}, seed=7)
    bus = network.bus("cf1", clock)
    got = []
    bus.subscribe(keys.mocap_all("lab"), lambda r: got.append(r))
    for k in range(2000):
        network.publish("lab", keys.mocap("lab", "h1"), _pose("h1", T0 + k * 0.01, k), T0 + k * 0.01)
    _drain(network, clock, T0 + 100)
    assert 0.6 < len(got) / 2000 < 0.8


def test_wire_round_trip_rejects_a_payload_that_does_not_match_its_key():
    clock, network, bus = _one_endpoint(frozenset({"plan"}))
    got = []
    bus.subscribe(keys.plans_all("lab"), lambda r: got.append(r.message), expected=wire.Plan)
    network.publish("cf1", keys.plan("lab", "cf1"), _plan("cf1", T0, 1), T0)
    network.publish("cf3", keys.plan("lab", "cf3"), _plan("cf1", T0, 2), T0)  # cf1's plan on cf3's key
    _drain(network, clock, T0 + 1)
    assert [m.seq for m in got] == [1]
    assert isinstance(got[0], wire.Plan) and got[0].positions.shape == (1, 3)
    assert bus.rejections.snapshot() == {"key_mismatch": 1}


def test_min_interval_skips_per_key_like_the_transport():
    clock, network, bus = _one_endpoint()
    got = []
    bus.subscribe(keys.mocap_all("lab"), lambda r: got.append(r.message.body), min_interval_s=0.05)
    for k in range(10):  # 100 Hz of two bodies: each kept at 20 Hz
        for body in ("h1", "h2"):
            network.publish("lab", keys.mocap("lab", body), _pose(body, T0 + k * 0.01, k), T0 + k * 0.01)
    _drain(network, clock, T0 + 1)
    assert got.count("h1") == 2 and got.count("h2") == 2


def test_a_rejected_pose_does_not_take_a_valid_ones_rate_slot():
    """Checks before the rate limit: a forged pose on h1's key must not shut out h1's own just after it."""
    clock, network, bus = _one_endpoint(frozenset({"mocap"}))
    got = []
    bus.subscribe(keys.mocap_all("lab"), lambda r: got.append(r.message.seq), expected=wire.Pose, min_interval_s=0.05)
    network.publish("lab", keys.mocap("lab", "h1"), _pose("cf2", T0, 1), T0)  # cf2's pose on h1's key
    network.publish("lab", keys.mocap("lab", "h1"), _pose("h1", T0 + 0.01, 2), T0 + 0.01)
    _drain(network, clock, T0 + 1)
    assert got == [2]
    assert bus.rejections.snapshot() == {"key_mismatch": 1}


def test_receive_side_impairment_holds_in_simulated_time():
    clock, network, bus = _one_endpoint()
    got = []
    bus.subscribe(keys.mocap_all("lab"), lambda r: got.append((clock.t, r.received_at)),
                  impairment=Impairment(delay_s=0.1, seed=2))
    network.publish("lab", keys.mocap("lab", "h1"), _pose("h1", T0), T0)
    _drain(network, clock, T0 + 1)
    assert got == [(pytest.approx(T0 + 0.1), pytest.approx(T0 + 0.1))]


def test_liveliness_history_and_loss():
    clock = SimClock(T0)
    network = SimNetwork({}, seed=0)
    a, b = network.bus("cf1", clock), network.bus("cf2", clock)
    a.declare_token(keys.alive("lab", "cf1"))
    seen = []
    b.watch_liveliness(keys.alive_all("lab"), lambda key, alive: seen.append((key, alive)))
    network.undeclare_token(keys.alive("lab", "cf1"))
    assert seen == [(keys.alive("lab", "cf1"), True), (keys.alive("lab", "cf1"), False)]


# -- the key matcher against zenoh's own key-expression matching --------------------------------
# Every key the fleet publishes on and every pattern it subscribes with (runtime/keys.py), plus the
# router's access-control patterns (security/acl.py) and keys of another fleet that must not match.
_KEYS = [
    keys.mocap("lab", "cf1"), keys.mocap("lab", "h1"), keys.plan("lab", "cf1"), keys.plan("lab", "cf2"),
    keys.status("lab", "cf1"), keys.command("lab", "cf1", "alice"), keys.command("lab", "all", "bob"),
    keys.alive("lab", "cf1"), keys.truth("lab"), keys.bridge_status("lab"), keys.alive_bridge("lab"),
    keys.mocap("other", "cf1"), keys.plan("other", "cf1"), "scaffold/lab", "scaffold/lab/robot/cf1/plan/extra",
]
_PATTERNS = [
    keys.everything("lab"), keys.mocap_all("lab"), keys.plans_all("lab"), keys.statuses_all("lab"),
    keys.commands_to("lab", "cf1"), keys.commands_to("lab", "all"), "scaffold/lab/cmd/*/*", keys.alive_all("lab"),
    keys.truth_all("lab"), keys.plan("lab", "cf1"), keys.mocap("lab", "cf1"),
    "scaffold/lab/robot/cf1/**", "scaffold/lab/cmd/*/alice", "scaffold/lab/alive/**", "scaffold/lab/bridge/*/status",
    "scaffold/*/mocap/*", "scaffold/**/plan", "**", "scaffold/lab/**/cf1", "scaffold/lab/*/*/*",
]


@pytest.mark.parametrize("pattern", _PATTERNS)
def test_key_matches_agrees_with_zenoh(pattern):
    import zenoh

    expr = zenoh.KeyExpr(pattern)
    for key in _KEYS:
        assert key_matches(pattern, key) == expr.includes(zenoh.KeyExpr(key)), (pattern, key)
        assert key_matches(pattern, key) == expr.intersects(zenoh.KeyExpr(key)), (pattern, key)


def test_the_matcher_is_not_trivially_true():
    assert sum(key_matches(p, k) for p in _PATTERNS for k in _KEYS) not in (0, len(_PATTERNS) * len(_KEYS))
