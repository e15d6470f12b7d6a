"""``scaffold keys``: the CA, one certificate per process, permissions, renewal, rotation, export."""

from __future__ import annotations

import shutil
import stat
import subprocess
from pathlib import Path

import pytest

from scaffold_agents.cli import main as scaffold
from scaffold_agents.security.certs import KeyStore, KeysError, read_certificate
from tests.security.conftest import tls_fleet

pytestmark = pytest.mark.process  # the keys are made with openssl (module fixtures)

EXPECTED = {"router", "lab", "mocap", "recorder", "monitor", "robot-cf1", "robot-cf2", "operator-alice"}


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def verifies(ca: Path, cert: Path) -> bool:
    proc = subprocess.run([shutil.which("openssl"), "verify", "-CAfile", str(ca), "-purpose", "sslclient", str(cert)],
                          capture_output=True, text=True)
    return proc.returncode == 0


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    folder = tmp_path_factory.mktemp("keys")
    fleet_path = tls_fleet(folder)
    keys = folder / "keys"
    assert scaffold(["keys", "init", "--fleet", str(fleet_path), "--out", str(keys), "--host", "lab-server.local",
                     "--operator", "bob"]) == 0
    return fleet_path, KeyStore(keys)


def test_init_makes_one_certificate_per_process_named_for_its_role(made):
    _, store = made
    assert set(store.names()) == EXPECTED | {"operator-bob"}
    ca = read_certificate(store.ca_cert)
    for name in store.names():
        cert = read_certificate(store.cert(name))
        assert cert.subject_cn == name and cert.issuer_cn == ca.subject_cn
        assert verifies(store.trust_bundle, store.cert(name))
        assert 360 < cert.days_left <= 366
    serials = {read_certificate(store.cert(n)).serial for n in store.names()}
    assert len(serials) == len(store.names())
    # The router's certificate names every host a client dials (the fleet's endpoints, loopback, --host).
    router = read_certificate(store.cert("router"))
    assert {"IP:127.0.0.1", "DNS:localhost", "DNS:lab-server.local"} <= set(router.sans)


def test_keys_are_private_and_the_ca_key_is_apart(made):
    _, store = made
    assert mode(store.root) == 0o700 and mode(store.ca_dir) == 0o700
    assert mode(store.ca_key) == 0o600
    for name in store.names():
        assert mode(store.key(name)) == 0o600
        assert mode(store.cert(name)) == 0o644
    assert not (store.root / "ca.key").exists(), "the CA key must not sit next to the processes' files"


def test_init_refuses_to_overwrite_a_ca(made, capsys):
    fleet_path, store = made
    assert scaffold(["keys", "init", "--fleet", str(fleet_path), "--out", str(store.root)]) == 2
    assert "already holds a CA" in capsys.readouterr().err


def test_a_process_refuses_a_key_others_can_read(tmp_path, made):
    _, store = made
    copy = KeyStore(tmp_path / "copy")
    assert scaffold(["keys", "export", "--keys", str(store.root), "--name", "robot-cf1", "--out", str(copy.root)]) == 0
    assert sorted(p.name for p in copy.root.iterdir()) == ["ca.crt", "robot-cf1.crt", "robot-cf1.key"]
    assert mode(copy.key("robot-cf1")) == 0o600
    copy.check_identity("robot-cf1")
    copy.key("robot-cf1").chmod(0o644)
    with pytest.raises(KeysError, match="chmod 600"):
        copy.check_identity("robot-cf1")
    with pytest.raises(KeysError, match="missing"):
        copy.check_identity("robot-cf2")


def copy_of(made, folder: Path) -> tuple[Path, Path]:
    fleet_path, store = made
    keys = folder / "keys"
    shutil.copytree(store.root, keys)
    return fleet_path, keys


def test_issue_renews_one_certificate_and_retires_the_old_one(tmp_path, made):
    _, keys = copy_of(made, tmp_path)
    store = KeyStore(keys)
    before = read_certificate(store.cert("robot-cf1"))
    old_key = store.key("robot-cf1").read_bytes()
    assert scaffold(["keys", "issue", "--keys", str(keys), "--name", "robot-cf1", "--days", "30"]) == 0
    after = read_certificate(store.cert("robot-cf1"))
    assert after.serial != before.serial and store.key("robot-cf1").read_bytes() != old_key
    assert 29 < after.days_left <= 31
    assert verifies(store.trust_bundle, store.cert("robot-cf1"))
    retired = list((keys / "retired").glob("*/robot-cf1.crt"))
    assert len(retired) == 1 and read_certificate(retired[0]).serial == before.serial
    # The router's renewal keeps the hosts its clients dial.
    router_before = read_certificate(store.cert("router")).sans
    assert scaffold(["keys", "issue", "--keys", str(keys), "--name", "router"]) == 0
    assert read_certificate(store.cert("router")).sans == router_before
    # A new operator joins the same way.
    assert scaffold(["keys", "issue", "--keys", str(keys), "--name", "operator-carol"]) == 0
    assert "operator-carol" in store.names()


def test_rotate_replaces_the_ca_and_every_certificate(tmp_path, made):
    fleet_path, keys = copy_of(made, tmp_path)
    store = KeyStore(keys)
    old_ca = keys / "old-ca.crt"
    shutil.copyfile(store.trust_bundle, old_ca)
    old_robot = tmp_path / "old-robot.crt"
    shutil.copyfile(store.cert("robot-cf1"), old_robot)
    assert scaffold(["keys", "rotate", "--fleet", str(fleet_path), "--keys", str(keys)]) == 0
    # Every certificate (operators added after init too) is re-issued under the new CA, and only it is trusted.
    assert set(store.names()) == EXPECTED | {"operator-bob"}
    for name in store.names():
        assert verifies(store.trust_bundle, store.cert(name))
        assert not verifies(old_ca, store.cert(name))
    assert not verifies(store.trust_bundle, old_robot)
    assert list((keys / "retired").glob("*/ca/ca.key"))


def test_keys_errors_are_one_line(tmp_path, capsys, made):
    assert scaffold(["keys", "issue", "--keys", str(tmp_path / "none"), "--name", "robot-cf1"]) == 2
    assert "CA's private key" in capsys.readouterr().err
    fleet_path, _ = made
    assert scaffold(["keys", "init", "--fleet", str(fleet_path), "--out", str(tmp_path / "k"), "--days", "9000"]) == 2
    assert "--days" in capsys.readouterr().err
    assert scaffold(["keys", "issue", "--keys", str(tmp_path / "none"), "--name", "bad name"]) == 2
    capsys.readouterr()
    _, store = made
    assert scaffold(["keys", "issue", "--keys", str(store.root), "--name", "robot-cf1", "--days", "2000"]) == 2
    assert "the CA expires in" in capsys.readouterr().err

