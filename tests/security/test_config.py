"""The fleet file's ``[zenoh.tls]`` table and ``insecure``: what is accepted, refused and warned about."""

from __future__ import annotations

import logging

import pytest

from scaffold_agents.runtime import transport
from scaffold_agents.runtime.config import ConfigError, Zenoh, parse_fleet
from scaffold_agents.runtime.transport import TransportError, tls_settings, zenoh_config
from scaffold_agents.security.acl import access_control, permissions
from scaffold_agents.security.identities import fleet_identities

BASE = """
name = "lab"
[arena]
min = [0, 0, 0]
max = [10, 8, 3]
[[robots]]
id = "cf1"
priority = 0
uri = "udp://127.0.0.1:19850"
start = [1, 1, 0]
goal = [9, 7, 0]
[[robots]]
id = "cf2"
priority = 1
uri = "udp://127.0.0.1:19851"
start = [1, 7, 0]
goal = [9, 1, 0]
"""

TLS = BASE + """
[zenoh]
mode = "client"
connect = ["tls/10.0.0.5:7447"]
router = "tls/0.0.0.0:7447"
[zenoh.tls]
keys_dir = "/etc/scaffold/keys"
operators = ["alice", "bob"]
"""


def test_a_tls_fleet_parses():
    fleet = parse_fleet(TLS)
    assert fleet.zenoh.tls.keys_dir == "/etc/scaffold/keys" and fleet.zenoh.tls.verify_name
    names = [i.name for i in fleet_identities(fleet)]
    assert names == ["router", "lab", "mocap", "recorder", "monitor", "robot-cf1", "robot-cf2",
                     "operator-alice", "operator-bob"]


@pytest.mark.parametrize("mutation, expected", [
    (lambda t: t.replace('connect = ["tls/', 'connect = ["tcp/'), "every endpoint must be tls/"),
    (lambda t: t.replace('mode = "client"', 'mode = "peer"'), "client of the router"),
    (lambda t: t.replace("[zenoh.tls]", "insecure = true\n[zenoh.tls]"), "contradict"),
    (lambda t: t.replace('operators = ["alice", "bob"]', 'operators = ["alice", "alice"]'), "twice"),
    (lambda t: t.replace('operators = ["alice", "bob"]', 'operators = ["operator alice"]'), "operators[0]"),
    (lambda t: t.replace('keys_dir = "/etc/scaffold/keys"', ""), "keys_dir: required"),
])
def test_tls_mistakes_are_refused(mutation, expected):
    with pytest.raises(ConfigError, match=expected.replace("[", r"\[").replace("]", r"\]")):
        parse_fleet(mutation(TLS))


@pytest.mark.parametrize("zenoh_table, ok", [
    ('[zenoh]\nmode = "client"\nconnect = ["tcp/127.0.0.1:7447"]\nrouter = "tcp/127.0.0.1:7447"', True),
    ('[zenoh]\nmode = "peer"\nlisten = ["tcp/[::1]:7447"]', True),
    ('[zenoh]\nmode = "client"\nconnect = ["tcp/192.168.10.1:7447"]', False),
    ('[zenoh]\nmode = "client"\nconnect = ["tcp/localhost:7447"]\nrouter = "tcp/0.0.0.0:7447"', False),
    ('[zenoh]\nmulticast_scouting = true', False),
    ('[zenoh]\nmode = "client"\nconnect = ["tcp/192.168.10.1:7447"]\ninsecure = true', True),
    ('[zenoh]\nmulticast_scouting = true\ninsecure = true', True),
])
def test_plain_tcp_beyond_this_machine_must_be_said_out_loud(zenoh_table, ok):
    text = BASE + zenoh_table
    if ok:
        parse_fleet(text)
    else:
        with pytest.raises(ConfigError, match="insecure = true"):
            parse_fleet(text)


def test_plain_tcp_warns(caplog, monkeypatch):
    monkeypatch.setattr(transport, "_warned", set())
    with caplog.at_level(logging.WARNING, logger="scaffold.transport"):
        zenoh_config(Zenoh(mode="client", connect=["tcp/192.168.1.1:7447"], insecure=True))
        zenoh_config(Zenoh(mode="client", connect=["tcp/127.0.0.1:7447"]))
        zenoh_config(Zenoh(mode="client"), connect=["tcp/10.1.2.3:7447"])  # an override beyond loopback
    text = caplog.text
    assert "insecure: plain TCP (tcp/192.168.1.1:7447): anyone who can reach these ports" in text
    assert "plain TCP on this machine (tcp/127.0.0.1:7447)" in text
    assert "plain TCP (tcp/10.1.2.3:7447): anyone who can reach these ports" in text


@pytest.mark.process
def test_a_tls_process_needs_its_identity_and_its_files(tmp_path, monkeypatch):
    settings = parse_fleet(TLS.replace("/etc/scaffold/keys", str(tmp_path / "keys"))).zenoh
    monkeypatch.delenv("SCAFFOLD_IDENTITY", raising=False)
    monkeypatch.delenv("SCAFFOLD_KEYS_DIR", raising=False)
    with pytest.raises(TransportError, match="SCAFFOLD_IDENTITY"):
        zenoh_config(settings)
    with pytest.raises(TransportError, match="scaffold keys init"):
        zenoh_config(settings, identity="robot-cf1")
    from scaffold_agents.security.certs import KeyStore

    store = KeyStore(tmp_path / "elsewhere")
    store.create_ca("lab")
    store.issue("robot-cf1")
    monkeypatch.setenv("SCAFFOLD_KEYS_DIR", str(store.root))
    monkeypatch.setenv("SCAFFOLD_IDENTITY", "robot-cf1")
    values = tls_settings(settings, None)
    assert values["transport/link/protocols"] == ["tls"]
    assert values["transport/link/tls/enable_mtls"] is True
    assert values["transport/link/tls/connect_certificate"] == str(store.cert("robot-cf1").resolve())
    assert values["transport/link/tls/root_ca_certificate"] == str(store.trust_bundle.resolve())
    zenoh_config(settings)  # zenoh accepts every key


def _allowed(rules: list[dict], flow: str, message: str, key: str) -> bool:
    import zenoh

    target = zenoh.KeyExpr(key)
    return any(flow in r["flows"] and message in r["messages"]
               and any(zenoh.KeyExpr(k).includes(target) for k in r["key_exprs"]) for r in rules)


def test_the_rules_follow_the_role_table():
    fleet = parse_fleet(TLS)
    config = access_control(fleet)
    assert config["enabled"] and config["default_permission"] == "deny"
    by_subject = {p["subjects"][0]: [r for r in config["rules"] if r["id"] in p["rules"]] for p in config["policies"]}
    assert {s["id"]: s["cert_common_names"] for s in config["subjects"]} == {n: [n] for n in by_subject}
    p = "scaffold/lab"
    writes = {
        "robot-cf1": [f"{p}/robot/cf1/plan", f"{p}/robot/cf1/status"],
        "lab": [f"{p}/mocap/h1", f"{p}/mocap/cf1", f"{p}/truth/bodies"],
        "mocap": [f"{p}/mocap/h1", f"{p}/mocap/cf1", f"{p}/bridge/mocap/status"],
        "operator-alice": [f"{p}/cmd/all/alice", f"{p}/cmd/cf2/alice", f"{p}/cmd/cf1/alice"],
        "operator-bob": [f"{p}/cmd/cf1/bob", f"{p}/cmd/cf2/bob", f"{p}/cmd/all/bob"],  # each operator only on its own name
        "recorder": [],
        "monitor": [],
    }
    every_key = sorted({k for ks in writes.values() for k in ks} | {f"{p}/robot/cf2/plan"})
    for name, allowed in writes.items():
        for key in every_key:
            assert _allowed(by_subject[name], "ingress", "put", key) == (key in allowed), (name, key)
    # Reads: what each role's subscriptions need, and nothing a robot has no business with.
    robot = by_subject["robot-cf1"]
    for key in (f"{p}/mocap/h1", f"{p}/robot/cf2/plan", f"{p}/cmd/cf1/alice", f"{p}/cmd/all/bob"):
        assert _allowed(robot, "egress", "put", key), key
    for key in (f"{p}/cmd/cf2/alice", f"{p}/truth/bodies", f"{p}/robot/cf2/status"):
        assert not _allowed(robot, "egress", "put", key), key
    assert _allowed(robot, "ingress", "liveliness_token", f"{p}/alive/robot/cf1")
    assert not _allowed(robot, "ingress", "liveliness_token", f"{p}/alive/robot/cf2")
    assert _allowed(by_subject["recorder"], "egress", "put", f"{p}/truth/bodies")
    assert not _allowed(by_subject["lab"], "egress", "put", f"{p}/cmd/all/alice")
    assert permissions(fleet, fleet_identities(fleet)[0]).writes == ["**"]  # the router, for router links
