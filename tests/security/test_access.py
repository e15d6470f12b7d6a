"""Mutual TLS and the router's access control, end to end on localhost.

The router is a real ``scaffold router --fleet F``
process; every other party is its own zenoh client session holding one
certificate made by ``scaffold keys init``.
"""

from __future__ import annotations

import shutil
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import zenoh

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.transport import Received, Transport, TransportError, zenoh_config
from scaffold_agents.security.certs import KeyStore
from tests.security.conftest import make_secure_fleet

pytestmark = pytest.mark.process  # the keys are made with openssl (module fixtures)

FLEET = "lab"


def plan(robot_id: str, seq: int = 1) -> wire.Plan:
    t = time.time()
    return wire.Plan(robot_id=robot_id, priority=0, seq=seq, made_at=t, committed_until=t + 0.6,
                     times=np.array([t, t + 1.0]), positions=np.zeros((2, 3)), velocities=np.zeros((2, 3)),
                     teb_m=(0.1, 0.1, 0.1), body_radius_m=0.1, speed_limit_mps=0.4, goal=(1.0, 1.0, 1.0))


def estop(target: str, sender: str) -> wire.Command:
    return wire.Command(target=target, action="estop", sender=sender, t=time.time())


class Inbox:
    """Every valid message one session receives, by key."""

    def __init__(self, transport: Transport, *key_exprs: str) -> None:
        self.keys: Counter[str] = Counter()
        self.messages: list[wire.Message] = []
        self._lock = threading.Lock()
        for key_expr in key_exprs:
            transport.subscribe(key_expr, self._on)

    def _on(self, received: Received) -> None:
        with self._lock:
            self.keys[received.key] += 1
            self.messages.append(received.message)

    def count(self, key: str) -> int:
        with self._lock:
            return self.keys[key]

    def wait_for(self, key: str, timeout_s: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.count(key):
                return True
            time.sleep(0.02)
        return False


def open_as(fleet, name: str, **kwargs) -> Transport:
    return Transport.open(fleet.fleet.zenoh, identity=name, **kwargs)


class Sessions:
    """Sessions a test opens, all closed when it ends."""

    def __init__(self) -> None:
        self.opened: list[Transport] = []

    def __call__(self, transport: Transport) -> Transport:
        self.opened.append(transport)
        return transport

    def close(self) -> None:
        while self.opened:
            self.opened.pop().close()


@pytest.fixture
def sessions():
    opened = Sessions()
    yield opened
    opened.close()


def expired_copy(keys_dir: Path, name: str, folder: Path) -> Path:
    """A keys folder holding ``name``'s certificate from the fleet's CA, valid for one day in 2020."""
    store, out = KeyStore(keys_dir), KeyStore(folder)
    db = folder / "db"
    db.mkdir(parents=True)
    (db / "index.txt").touch()
    (db / "serial").write_text("01\n")
    (folder / "ca.cnf").write_text(
        f"[ca]\ndefault_ca = c\n[c]\ndatabase = {db}/index.txt\nnew_certs_dir = {db}\nserial = {db}/serial\n"
        f"certificate = {store.ca_cert}\nprivate_key = {store.ca_key}\ndefault_md = sha256\npolicy = p\n"
        f"unique_subject = no\nx509_extensions = leaf\n[p]\ncommonName = supplied\n[leaf]\n"
        f"basicConstraints = critical, CA:FALSE\nkeyUsage = critical, digitalSignature\n"
        f"extendedKeyUsage = serverAuth, clientAuth\nsubjectAltName = DNS:{name}\n")
    openssl = shutil.which("openssl")
    subprocess.run([openssl, "req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                    "-keyout", str(out.key(name)), "-out", str(folder / "r.csr"), "-subj", f"/CN={name}"],
                   check=True, capture_output=True)
    subprocess.run([openssl, "ca", "-batch", "-config", str(folder / "ca.cnf"), "-in", str(folder / "r.csr"),
                    "-out", str(out.cert(name)), "-startdate", "20200101000000Z", "-enddate", "20200102000000Z",
                    "-notext"], check=True, capture_output=True)
    out.key(name).chmod(0o600)
    shutil.copyfile(store.trust_bundle, out.trust_bundle)
    # It is the fleet's own certificate: only its dates are wrong.
    verify = [openssl, "verify", "-CAfile", str(out.trust_bundle), str(out.cert(name))]
    assert subprocess.run([*verify[:2], "-no_check_time", *verify[2:]], capture_output=True).returncode == 0
    assert subprocess.run(verify, capture_output=True).returncode != 0
    return folder


def test_without_a_valid_certificate_nothing_connects(secure_fleet, sessions, tmp_path):
    fleet = secure_fleet
    settings, endpoint = fleet.fleet.zenoh, fleet.endpoint
    # Control: a genuine certificate connects.
    sessions(open_as(fleet, "robot-cf1", timeout_s=5))
    # No client certificate at all (the CA is known, so only mutual authentication stops it).
    config = zenoh.Config()
    for path, value in (("mode", '"client"'), ("connect/endpoints", f'["{endpoint}"]'),
                        ("scouting/multicast/enabled", "false"),
                        ("transport/link/tls/root_ca_certificate", f'"{fleet.keys / "ca.crt"}"')):
        config.insert_json5(path, value)
    with pytest.raises(zenoh.ZError):
        sessions(Transport(zenoh.open(config)))
    # A certificate with the right name from another CA.
    other = KeyStore(tmp_path / "other")
    other.create_ca(FLEET)
    other.issue("robot-cf1")
    other.issue("router", hosts=["127.0.0.1"])
    with pytest.raises(TransportError):
        sessions(Transport.open(settings.model_copy(update={"tls": settings.tls.model_copy(
            update={"keys_dir": str(other.root)})}), identity="robot-cf1", timeout_s=1.5))
    # The fleet's CA and the right name, but expired.
    expired = expired_copy(fleet.keys, "robot-cf1", tmp_path / "expired")
    with pytest.raises(TransportError):
        sessions(Transport.open(settings.model_copy(update={"tls": settings.tls.model_copy(
            update={"keys_dir": str(expired)})}), identity="robot-cf1", timeout_s=1.5))
    # Plain TCP to the TLS port.
    plain = "tcp/" + endpoint.split("/", 1)[1]
    with pytest.raises(TransportError):
        sessions(Transport.open(Zenoh(mode="client", connect=[plain]), timeout_s=1.5))
    # And a TLS process cannot be talked into plain TCP by an endpoint override.
    with pytest.raises(TransportError):
        sessions(open_as(fleet, "robot-cf1", connect=[plain], timeout_s=1.5))


def test_a_genuine_process_refuses_a_rogue_router(secure_fleet, sessions, tmp_path):
    fleet = secure_fleet
    rogue_keys = KeyStore(tmp_path / "rogue")
    rogue_keys.create_ca(FLEET)
    rogue_keys.issue("router", hosts=["127.0.0.1"])
    from scaffold_agents.runtime.net import free_port

    rogue_endpoint = f"tls/127.0.0.1:{free_port()}"
    rogue_settings = fleet.fleet.zenoh.model_copy(update={"tls": fleet.fleet.zenoh.tls.model_copy(
        update={"keys_dir": str(rogue_keys.root)})})
    rogue = zenoh.open(zenoh_config(rogue_settings, mode="router", connect=[], listen=[rogue_endpoint],
                                    identity="router"))
    try:
        with pytest.raises(TransportError):
            sessions(open_as(fleet, "robot-cf1", connect=[rogue_endpoint], timeout_s=1.5))
    finally:
        rogue.close()


def _attack(fleet, sessions) -> dict:
    """robot-cf1 forges cf2's plan, e-stops, a pose and cf2's liveliness; returns what others saw."""
    cf1 = sessions(open_as(fleet, "robot-cf1"))
    cf2 = sessions(open_as(fleet, "robot-cf2"))
    recorder = sessions(open_as(fleet, "recorder"))
    cf2_inbox = Inbox(cf2, keys.plans_all(FLEET), keys.commands_to(FLEET, "cf2"), keys.commands_to(FLEET, "all"),
                      keys.mocap_all(FLEET))
    recorder_inbox = Inbox(recorder, keys.everything(FLEET))
    alive: list[tuple[str, bool]] = []
    cf2.watch_liveliness(keys.alive_all(FLEET), lambda key, up: alive.append((key, up)))
    cf1.declare_token(keys.alive(FLEET, "cf1"))
    cf1.declare_token(keys.alive(FLEET, "cf2"))
    time.sleep(0.5)
    forged = [keys.plan(FLEET, "cf2"), keys.command(FLEET, "all", "cf1"), keys.command(FLEET, "cf2", "cf1"),
              keys.mocap(FLEET, "cf2")]
    for round_ in range(5):
        # Each forgery is well formed (its payload matches its key), so only the router can stop it.
        cf1.publish(keys.plan(FLEET, "cf2"), plan("cf2", round_))
        cf1.publish(keys.command(FLEET, "all", "cf1"), estop("all", "cf1"))
        cf1.publish(keys.command(FLEET, "cf2", "cf1"), estop("cf2", "cf1"))
        cf1.publish(keys.mocap(FLEET, "cf2"), wire.Pose(body="cf2", t=time.time(), position=(4.0, 3.0, 1.0)))
        # The marker: cf1's own plan, sent after the forgeries on the same link.
        cf1.publish(keys.plan(FLEET, "cf1"), plan("cf1", round_))
        time.sleep(0.05)
    own = keys.plan(FLEET, "cf1")
    assert cf2_inbox.wait_for(own) and recorder_inbox.wait_for(own), "cf1's own plan never arrived"
    time.sleep(0.3)
    return {
        "cf2": {key: cf2_inbox.count(key) for key in forged},
        "recorder": {key: recorder_inbox.count(key) for key in forged},
        "own_plans_at_cf2": cf2_inbox.count(own),
        "alive": sorted(set(alive)),
        "cf2_estopped": any(isinstance(m, wire.Command) for m in cf2_inbox.messages),
    }


def test_a_robot_cannot_forge_plans_estops_poses_or_liveliness(secure_fleet, sessions):
    fleet = secure_fleet
    seen = _attack(fleet, sessions)
    assert seen["own_plans_at_cf2"] >= 3
    assert seen["cf2"] == dict.fromkeys(seen["cf2"], 0), seen
    assert seen["recorder"] == dict.fromkeys(seen["recorder"], 0), seen
    assert not seen["cf2_estopped"]
    assert seen["alive"] == [(keys.alive(FLEET, "cf1"), True)]


def test_without_the_rules_the_same_forgeries_go_through(secure_fleet, sessions, tmp_path):
    """The control for the test above: TLS alone authenticates, it is the access control that stops cf1."""
    fleet = make_secure_fleet(tmp_path / "open", extra="access_control = false", keys=secure_fleet.keys)
    try:
        seen = _attack(fleet, sessions)
    finally:
        sessions.close()
        fleet.group.stop_all(5.0)
    assert all(count > 0 for count in seen["cf2"].values()), seen
    assert seen["cf2_estopped"]
    assert (keys.alive(FLEET, "cf2"), True) in seen["alive"]


def test_an_operator_can_estop_and_a_robot_sees_who(secure_fleet, sessions):
    fleet = secure_fleet
    cf2 = sessions(open_as(fleet, "robot-cf2"))
    inbox = Inbox(cf2, keys.commands_to(FLEET, "cf2"), keys.commands_to(FLEET, "all"))
    alice = sessions(open_as(fleet, "operator-alice"))
    time.sleep(0.3)
    for _ in range(3):
        alice.publish(keys.command(FLEET, "all", "alice"), estop("all", "alice"))
        alice.publish(keys.command(FLEET, "cf2", "alice"), wire.Command(target="cf2", action="land", sender="alice",
                                                                        t=time.time()))
        time.sleep(0.05)
    assert inbox.wait_for(keys.command(FLEET, "all", "alice")) and inbox.wait_for(keys.command(FLEET, "cf2", "alice"))
    assert {(m.action, m.sender) for m in inbox.messages} == {("estop", "alice"), ("land", "alice")}


def test_only_the_lab_publishes_truth_and_unknown_names_get_nothing(secure_fleet, sessions):
    fleet = secure_fleet
    KeyStore(fleet.keys).issue("robot-cf9")  # signed by the fleet's CA, but no robot of the fleet
    lab = sessions(open_as(fleet, "lab"))
    alice = sessions(open_as(fleet, "operator-alice"))
    stranger = sessions(open_as(fleet, "robot-cf9"))
    recorder = sessions(open_as(fleet, "recorder"))
    rec = Inbox(recorder, keys.everything(FLEET))
    stranger_inbox = Inbox(stranger, keys.everything(FLEET))
    time.sleep(0.3)
    def truth(body: str) -> wire.Truth:
        return wire.Truth(t=time.time(), ids=[body], kinds=["robot"], positions=np.zeros((1, 3)),
                          velocities=np.zeros((1, 3)), radii=np.array([0.1]), motors_on=[False])

    for _ in range(4):
        alice.publish(keys.truth(FLEET), truth("forged"))
        stranger.publish(keys.command(FLEET, "all", "cf9"), estop("all", "cf9"))
        lab.publish(keys.mocap(FLEET, "h1"), wire.Pose(body="h1", t=time.time(), position=(1.0, 1.0, 0.0)))
        lab.publish(keys.truth(FLEET), truth("cf1"))
        time.sleep(0.05)
    assert rec.wait_for(keys.truth(FLEET)) and rec.wait_for(keys.mocap(FLEET, "h1"))
    time.sleep(0.3)
    assert rec.count(keys.command(FLEET, "all", "cf9")) == 0
    truths = [m for m in rec.messages if isinstance(m, wire.Truth)]
    assert truths and all(m.ids == ["cf1"] for m in truths), [m.ids for m in truths]
    # The stranger hears nothing from the fleet (its own publications aside, which zenoh delivers locally).
    assert all(key == keys.command(FLEET, "all", "cf9") for key in stranger_inbox.keys), stranger_inbox.keys


def test_liveliness_of_a_closed_robot_goes_away_through_the_rules(secure_fleet, sessions):
    fleet = secure_fleet
    cf2 = sessions(open_as(fleet, "robot-cf2"))
    changes: list[tuple[str, bool]] = []
    cf2.watch_liveliness(keys.alive_all(FLEET), lambda key, up: changes.append((key, up)))
    cf1 = open_as(fleet, "robot-cf1")
    cf1.declare_token(keys.alive(FLEET, "cf1"))
    deadline = time.monotonic() + 5
    while (keys.alive(FLEET, "cf1"), True) not in changes and time.monotonic() < deadline:
        time.sleep(0.02)
    cf1.close()
    while (keys.alive(FLEET, "cf1"), False) not in changes and time.monotonic() < deadline + 5:
        time.sleep(0.02)
    assert changes == [(keys.alive(FLEET, "cf1"), True), (keys.alive(FLEET, "cf1"), False)]


def test_the_zenohd_config_is_the_same_router(secure_fleet, sessions, tmp_path, capsys):
    """``scaffold keys zenohd`` prints a config the Rust router loads; a session opened from it
    enforces the same rules (the Python binding parses zenoh configs with the same Rust code)."""
    from scaffold_agents.cli import main as scaffold
    from scaffold_agents.runtime.net import free_port

    endpoint = f"tls/127.0.0.1:{free_port()}"
    assert scaffold(["keys", "zenohd", "--fleet", str(secure_fleet.path), "--listen", endpoint]) == 0
    text = capsys.readouterr().out
    router = zenoh.open(zenoh.Config.from_json5(text))
    try:
        cf1 = sessions(open_as(secure_fleet, "robot-cf1", connect=[endpoint]))
        cf2 = sessions(open_as(secure_fleet, "robot-cf2", connect=[endpoint]))
        inbox = Inbox(cf2, keys.commands_to(FLEET, "all"), keys.plans_all(FLEET))
        time.sleep(0.3)
        for _ in range(3):
            cf1.publish(keys.command(FLEET, "all", "cf1"), estop("all", "cf1"))
            cf1.publish(keys.plan(FLEET, "cf1"), plan("cf1"))
            time.sleep(0.05)
        assert inbox.wait_for(keys.plan(FLEET, "cf1"))
        time.sleep(0.2)
        assert inbox.count(keys.command(FLEET, "all", "cf1")) == 0
    finally:
        sessions.close()
        router.close()


def test_an_operator_cannot_send_as_another(secure_fleet, sessions, caplog):
    """Two operator certificates: alice may not claim bob's name, whichever key she tries."""
    fleet = secure_fleet
    cf2 = sessions(open_as(fleet, "robot-cf2"))
    inbox = Inbox(cf2, keys.commands_to(FLEET, "cf2"), keys.commands_to(FLEET, "all"))  # as RobotNode subscribes
    alice = sessions(open_as(fleet, "operator-alice"))
    bob = sessions(open_as(fleet, "operator-bob"))
    time.sleep(0.3)
    with caplog.at_level("WARNING", logger="scaffold.transport"):
        for _ in range(3):
            # On bob's key: the router's rules drop it (operator-alice may put on cmd/*/alice only).
            alice.publish(keys.command(FLEET, "cf2", "bob"), estop("cf2", "bob"))
            # On her own key, claiming bob: the robot's transport drops it (the key's sender is the proven one).
            alice.publish(keys.command(FLEET, "all", "alice"), estop("all", "bob"))
            time.sleep(0.05)
        for _ in range(3):  # the genuine ones, after the forgeries on the same links
            alice.publish(keys.command(FLEET, "cf2", "alice"), wire.Command(target="cf2", action="land",
                                                                            sender="alice", t=time.time()))
            bob.publish(keys.command(FLEET, "cf2", "bob"), wire.Command(target="cf2", action="takeoff",
                                                                        sender="bob", t=time.time()))
            time.sleep(0.05)
        assert inbox.wait_for(keys.command(FLEET, "cf2", "alice")) and inbox.wait_for(keys.command(FLEET, "cf2", "bob"))
        time.sleep(0.3)
    assert {(m.action, m.sender) for m in inbox.messages} == {("land", "alice"), ("takeoff", "bob")}
    assert inbox.count(keys.command(FLEET, "all", "alice")) == 0
    assert cf2.rejections.snapshot() == {"forged_sender": 3}
    assert "the key is operator 'alice''s but the command claims sender 'bob'" in caplog.text


def test_scaffold_command_refuses_a_sender_its_certificate_does_not_name(secure_fleet, capsys):
    from scaffold_agents.cli import main as scaffold

    code = scaffold(["command", "--fleet", str(secure_fleet.path), "--identity", "operator-alice",
                     "--sender", "bob", "cf1", "land"])
    assert code == 2
    assert "operator-bob" in capsys.readouterr().err
