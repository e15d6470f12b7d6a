"""The router's access-control rules, derived from the fleet file.

Zenoh enforces ``access_control`` on the faces of the session it is configured
on; a fleet's router is the one session every client's traffic enters by, and
each client's face is known by the common name of the certificate it showed
(mutual TLS). So the router holds the rules and matches every face to one
identity (:mod:`scaffold_agents.security.identities`). Everything not allowed
is denied (``default_permission = "deny"``), in both directions:

- *ingress* (what the router accepts from a client): ``put``/``delete`` on the
  keys its role may write, liveliness tokens on its own liveliness key,
  subscriber and liveliness-subscriber declarations (and liveliness queries)
  on what it may read;
- *egress* (what the router sends to a client): publications and liveliness
  tokens on what it may read, and subscriber declarations on what it may
  write (so its publishers know someone listens).

What each role may do (``P`` = ``scaffold/<fleet>``):

| role | writes | liveliness token | reads |
|---|---|---|---|
| robot ``<id>`` | ``P/robot/<id>/**`` | ``P/alive/robot/<id>`` | ``P/mocap/**``, ``P/robot/*/plan``, ``P/cmd/<id>/*``, ``P/cmd/all/*``; tokens ``P/alive/**`` |
| lab | ``P/mocap/**``, ``P/truth/**`` | — | — |
| mocap | ``P/mocap/**``, ``P/bridge/*/status`` | ``P/alive/bridge/*`` | — |
| recorder, monitor | — | — | ``P/**``; tokens ``P/alive/**`` |
| operator ``<name>`` | ``P/cmd/*/<name>`` | — | ``P/robot/**``, ``P/mocap/**``, ``P/bridge/**``; tokens ``P/alive/**`` |
| router | everything (router-to-router links) | everything | everything |

So a robot cannot publish another robot's plan or any command, an operator
cannot publish a command on another operator's key (the key's last chunk is the
sender, which the robot checks against the command's ``sender``: the claim is
proven by the certificate), no one but the lab or the mocap bridge can publish
a pose, and only the lab publishes ground truth. A valid certificate whose name the fleet does not know gets nothing.
"""  # noqa: E501 (the table's rows cannot be wrapped)

from __future__ import annotations

from dataclasses import dataclass, field

from scaffold_agents.runtime.config import Fleet
from scaffold_agents.security.identities import Identity, fleet_identities

PUBLISH = ["put", "delete"]
_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


@dataclass(frozen=True)
class Permissions:
    """Key expressions one identity may write, hold liveliness tokens on, read, and watch."""

    writes: list[str] = field(default_factory=list)
    tokens: list[str] = field(default_factory=list)
    reads: list[str] = field(default_factory=list)
    watches: list[str] = field(default_factory=list)


def permissions(fleet: Fleet, identity: Identity) -> Permissions:
    p = f"scaffold/{fleet.name}"
    if identity.role == "robot":
        rid = identity.robot_id
        return Permissions(writes=[f"{p}/robot/{rid}/**"], tokens=[f"{p}/alive/robot/{rid}"],
                           reads=[f"{p}/mocap/**", f"{p}/robot/*/plan", f"{p}/cmd/{rid}/*", f"{p}/cmd/all/*"],
                           watches=[f"{p}/alive/**"])
    if identity.role == "lab":
        return Permissions(writes=[f"{p}/mocap/**", f"{p}/truth/**"])
    if identity.role == "mocap":
        return Permissions(writes=[f"{p}/mocap/**", f"{p}/bridge/*/status"], tokens=[f"{p}/alive/bridge/*"])
    if identity.role in ("recorder", "monitor"):
        return Permissions(reads=[f"{p}/**"], watches=[f"{p}/alive/**"])
    if identity.role == "operator":
        return Permissions(writes=[f"{p}/cmd/*/{identity.operator}"],
                           reads=[f"{p}/robot/**", f"{p}/mocap/**", f"{p}/bridge/**"],
                           watches=[f"{p}/alive/**"])
    if identity.role == "router":
        return Permissions(writes=["**"], tokens=["**"], reads=["**"], watches=["**"])
    raise ValueError(f"unknown role {identity.role!r}")


def _rules_for(identity: Identity, perms: Permissions, prefix: str) -> list[dict]:
    rules: list[dict] = []

    def rule(suffix: str, flow: str, messages: list[str], key_exprs: list[str]) -> None:
        if key_exprs:
            rules.append({"id": f"{identity.name}:{suffix}", "permission": "allow", "flows": [flow],
                          "messages": messages, "key_exprs": list(key_exprs)})

    if identity.role == "router":
        rule("all-in", "ingress", _ALL_MESSAGES, ["**"])
        rule("all-out", "egress", _ALL_MESSAGES, ["**"])
        return rules
    rule("write", "ingress", PUBLISH, perms.writes)
    # A client sends a publication only to subscribers it has heard of; a declaration like
    # robot/*/plan is not inside robot/<id>/**, so declarations are visible fleet-wide.
    rule("interest", "egress", ["declare_subscriber"], [prefix] if perms.writes else [])
    rule("token", "ingress", ["liveliness_token"], perms.tokens)
    rule("subscribe", "ingress", ["declare_subscriber"], perms.reads)
    rule("read", "egress", PUBLISH, perms.reads)
    rule("watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], perms.watches)
    rule("see-tokens", "egress", ["liveliness_token"], perms.watches)
    return rules


def access_control(fleet: Fleet) -> dict:
    """The ``access_control`` section of the fleet router's zenoh config."""
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    for identity in fleet_identities(fleet):
        own = _rules_for(identity, permissions(fleet, identity), f"scaffold/{fleet.name}/**")
        rules += own
        subjects.append({"id": identity.name, "cert_common_names": [identity.name]})
        policies.append({"id": identity.name, "subjects": [identity.name], "rules": [r["id"] for r in own]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
