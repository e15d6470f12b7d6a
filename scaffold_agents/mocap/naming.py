"""Which motion-capture rigid body is which robot or human of the fleet.

By default a rigid body named exactly like a robot or human id *is* that
robot or human (name the objects ``cf1``, ``h1``, ... in Vicon Tracker,
Motive or QTM). A lab whose objects already carry other names maps them
explicitly, ``--map Drone01=cf1,Helmet_A=h1``; an id that is mapped
explicitly is no longer matched by its own name, so one body can never feed
two ids. Every other body is unknown: counted and ignored.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import Fleet

_ID = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


def parse_map(specs: Iterable[str]) -> dict[str, str]:
    """Parse ``--map`` values (``NAME=ID[,NAME=ID...]``, repeatable) into {mocap name: fleet id}."""
    mapping: dict[str, str] = {}
    for spec in specs:
        for item in spec.split(","):
            item = item.strip()
            if not item:
                continue
            name, sep, target = item.rpartition("=")
            name, target = name.strip(), target.strip()
            if not sep or not name or not target:
                raise UserError(f"--map {item!r}: expected MOCAP_NAME=ID, e.g. --map Drone01=cf1")
            if name in mapping and mapping[name] != target:
                raise UserError(f"--map: rigid body {name!r} is mapped twice ({mapping[name]!r} and {target!r})")
            mapping[name] = target
    return mapping


@dataclass(frozen=True)
class BodyMap:
    """{mocap rigid-body name: fleet id}, and the kind of each id ("robot" or "human")."""

    ids_by_name: Mapping[str, str]
    kinds: Mapping[str, str]

    @classmethod
    def from_fleet(cls, fleet: Fleet, explicit: Mapping[str, str] | None = None) -> "BodyMap":
        kinds = {r.id: "robot" for r in fleet.robots} | {h.id: "human" for h in fleet.humans}
        explicit = dict(explicit or {})
        by_target: dict[str, str] = {}
        for name, target in explicit.items():
            if target not in kinds:
                raise UserError(
                    f"--map {name}={target}: {target!r} is not a robot or human of fleet {fleet.name!r} "
                    f"(ids: {', '.join(kinds)})"
                )
            if target in by_target:
                raise UserError(f"--map: rigid bodies {by_target[target]!r} and {name!r} both map to {target!r}")
            by_target[target] = name
        ids_by_name = {fleet_id: fleet_id for fleet_id in kinds if fleet_id not in by_target}
        for name, target in explicit.items():
            if name in ids_by_name and ids_by_name[name] != target:
                # e.g. --map cf2=cf1 without remapping cf2 itself: the body named cf2 now feeds cf1.
                del ids_by_name[name]
            ids_by_name[name] = target
        return cls(ids_by_name, kinds)

    def id_for(self, name: str) -> str | None:
        return self.ids_by_name.get(name)

    @property
    def ids(self) -> list[str]:
        return list(self.kinds)

    def name_for(self, fleet_id: str) -> str:
        for name, target in self.ids_by_name.items():
            if target == fleet_id:
                return name
        raise KeyError(fleet_id)

    def describe(self) -> str:
        """One line for the console: only the entries that are not the identity."""
        renamed = [f"{name}->{fid}" for name, fid in self.ids_by_name.items() if name != fid]
        same = [fid for name, fid in self.ids_by_name.items() if name == fid]
        parts = []
        if same:
            parts.append("by name: " + " ".join(same))
        if renamed:
            parts.append("mapped: " + " ".join(renamed))
        return "; ".join(parts)


def valid_identifier(name: str) -> bool:
    return bool(_ID.match(name))
