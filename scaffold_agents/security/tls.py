"""Zenoh's TLS settings for one process, and a whole ``zenohd`` config for a fleet's router.

Every link is mutual TLS: a process shows its own certificate on the links it
opens and on those it accepts, demands one from the other end, and trusts only
the fleet's CA bundle. ``transport/link/protocols = ["tls"]`` makes any other
endpoint fail to open instead of quietly going plain.
"""

from __future__ import annotations

from pathlib import Path

from scaffold_agents.runtime.config import Fleet


def link_settings(ca: Path, cert: Path, key: Path, *, verify_name: bool = True) -> dict[str, object]:
    """The ``transport/link/...`` values (zenoh 1.10 config paths) for mutual TLS with ``cert``/``key``."""
    return {
        "transport/link/protocols": ["tls"],
        "transport/link/tls/root_ca_certificate": str(ca),
        "transport/link/tls/enable_mtls": True,
        "transport/link/tls/verify_name_on_connect": verify_name,
        "transport/link/tls/close_link_on_expiration": True,
        "transport/link/tls/listen_certificate": str(cert),
        "transport/link/tls/listen_private_key": str(key),
        "transport/link/tls/connect_certificate": str(cert),
        "transport/link/tls/connect_private_key": str(key),
    }


def nest(flat: dict[str, object]) -> dict:
    """``{"a/b": 1}`` -> ``{"a": {"b": 1}}``."""
    out: dict = {}
    for path, value in flat.items():
        node = out
        *parents, leaf = path.split("/")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def zenohd_config(fleet: Fleet, keys_dir: str, listen: list[str] | None = None) -> dict:
    """A Rust ``zenohd`` config equivalent to ``scaffold router --fleet``:
    the same settings as the fleet's processes, the ``router`` certificate in ``keys_dir`` and,
    unless the fleet turns it off, the fleet's access-control rules."""
    from scaffold_agents.security.acl import access_control

    z = fleet.zenoh
    if z.tls is None:
        raise ValueError("the fleet file has no [zenoh.tls] table")
    keys = Path(keys_dir)
    flat: dict[str, object] = {
        "mode": "router",
        "listen/endpoints": listen or ([z.router] if z.router else []),
        "connect/endpoints": [],
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "timestamping/enabled": {"router": True, "peer": True, "client": True},
        "transport/link/tx/lease": z.lease_ms,
        "transport/shared_memory/enabled": False,
        **link_settings(keys / "ca.crt", keys / "router.crt", keys / "router.key", verify_name=z.tls.verify_name),
    }
    if z.tls.access_control:
        flat["access_control"] = access_control(fleet)
    return nest(flat)
