"""TLS fleets for the security tests: a fleet file on free ports, its keys, its router as a real process."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from scaffold_agents.cli import main as scaffold
from scaffold_agents.launch.processes import ProcessGroup, scaffold_command, wait_tcp
from scaffold_agents.runtime.config import Fleet, load_fleet
from tests.fleets import PAIR_SHORTENED, localized_fleet

TLS_TABLE = """
[zenoh.tls]
keys_dir = "{keys}"
operators = {operators}
{extra}
"""


def tls_fleet(folder: Path, *, extra: str = "", name: str = "pair", operators: tuple[str, ...] = ("alice",)) -> Path:
    """deploy/<name>.toml on free ports with every endpoint tls/ and a [zenoh.tls] table (keys not made)."""
    path = localized_fleet(name, folder, replace=PAIR_SHORTENED if name == "pair" else None)
    text = path.read_text().replace("tcp/127.0.0.1:", "tls/127.0.0.1:")
    path.write_text(text + TLS_TABLE.format(keys=folder / "keys", extra=extra, operators=json.dumps(list(operators))))
    return path


@dataclass
class SecureFleet:
    path: Path
    fleet: Fleet
    keys: Path
    group: ProcessGroup

    @property
    def endpoint(self) -> str:
        return self.fleet.zenoh.router

    def start_router(self) -> None:
        router = self.group.start("router", scaffold_command("router", "--fleet", str(self.path)))
        host, port = self.endpoint.split("/", 1)[1].rsplit(":", 1)
        assert wait_tcp(host, int(port), 15, router), router.tail()


def make_secure_fleet(folder: Path, extra: str = "", keys: Path | None = None,
                      operators: tuple[str, ...] = ("alice", "bob")) -> SecureFleet:
    """A TLS pair fleet in ``folder`` (operators alice and bob) with its router running; keys made by
    ``scaffold keys init`` (or ``keys``, an existing directory, reused)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = tls_fleet(folder, extra=extra, operators=operators)
    if keys is None:
        keys = folder / "keys"
        assert scaffold(["keys", "init", "--fleet", str(path), "--out", str(keys)]) == 0
    else:
        path.write_text(path.read_text().replace(str(folder / "keys"), str(keys)))
    fleet = SecureFleet(path, load_fleet(path), keys, ProcessGroup(folder / "logs"))
    fleet.start_router()
    return fleet


@pytest.fixture(scope="module")
def secure_fleet(tmp_path_factory):
    """The pair fleet over mutual TLS with access control, its router running for the whole module."""
    fleet = make_secure_fleet(tmp_path_factory.mktemp("secure"))
    yield fleet
    fleet.group.stop_all(5.0)
