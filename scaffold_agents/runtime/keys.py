"""Every key expression of the fleet (docs/design.md section 3), built and parsed here only.

    scaffold/<fleet>/mocap/<body>          Pose       lab or mocap bridge
    scaffold/<fleet>/robot/<id>/plan       Plan       robot
    scaffold/<fleet>/robot/<id>/status     Status     robot
    scaffold/<fleet>/cmd/<id>/<sender>     Command    operator <sender> (to robot <id>)
    scaffold/<fleet>/cmd/all/<sender>      Command    operator <sender> (to every robot)
    scaffold/<fleet>/alive/robot/<id>      liveliness token
    scaffold/<fleet>/truth/<name>          Truth      lab only
    scaffold/<fleet>/bridge/<name>/status  MocapStatus mocap bridge
    scaffold/<fleet>/alive/bridge/<name>   liveliness token of a mocap bridge
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

from scaffold_agents.runtime.wire import Command, Message, MocapStatus, Plan, Pose, Status, Truth

ROOT = "scaffold"
ALL = "all"
_ID = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


class KeyLayoutError(ValueError):
    """A key that is not one of the fleet's."""


def _check_id(name: str, what: str) -> str:
    if not _ID.match(name):
        raise KeyLayoutError(f"{what} {name!r} is not a valid id")
    return name


def prefix(fleet: str) -> str:
    return f"{ROOT}/{_check_id(fleet, 'fleet')}"


def everything(fleet: str) -> str:
    return f"{prefix(fleet)}/**"


def mocap(fleet: str, body: str) -> str:
    return f"{prefix(fleet)}/mocap/{_check_id(body, 'body')}"


def mocap_all(fleet: str) -> str:
    return f"{prefix(fleet)}/mocap/*"


def plan(fleet: str, robot_id: str) -> str:
    return f"{prefix(fleet)}/robot/{_check_id(robot_id, 'robot')}/plan"


def plans_all(fleet: str) -> str:
    return f"{prefix(fleet)}/robot/*/plan"


def status(fleet: str, robot_id: str) -> str:
    return f"{prefix(fleet)}/robot/{_check_id(robot_id, 'robot')}/status"


def statuses_all(fleet: str) -> str:
    return f"{prefix(fleet)}/robot/*/status"


def command(fleet: str, target: str, sender: str) -> str:
    """``target`` is a robot id or ``"all"``; ``sender`` the operator's name. The sender is in the key
    because the router's access control can only check keys: ``operator-<sender>`` may put on
    ``cmd/*/<sender>`` alone, so on a TLS fleet the key's sender is proven (docs/deploy.md, Security)."""
    return f"{prefix(fleet)}/cmd/{_check_id(target, 'target')}/{_check_id(sender, 'sender')}"


def commands_to(fleet: str, target: str) -> str:
    """Every operator's commands on ``target``'s key (a robot id or ``"all"``)."""
    return f"{prefix(fleet)}/cmd/{_check_id(target, 'target')}/*"


def alive(fleet: str, robot_id: str) -> str:
    return f"{prefix(fleet)}/alive/robot/{_check_id(robot_id, 'robot')}"


def alive_all(fleet: str) -> str:
    return f"{prefix(fleet)}/alive/robot/*"


def truth(fleet: str, name: str = "bodies") -> str:
    return f"{prefix(fleet)}/truth/{_check_id(name, 'truth stream')}"


def truth_all(fleet: str) -> str:
    return f"{prefix(fleet)}/truth/**"


def bridge_status(fleet: str, name: str = "mocap") -> str:
    return f"{prefix(fleet)}/bridge/{_check_id(name, 'bridge')}/status"


def alive_bridge(fleet: str, name: str = "mocap") -> str:
    return f"{prefix(fleet)}/alive/bridge/{_check_id(name, 'bridge')}"


@dataclass(frozen=True)
class ParsedKey:
    fleet: str
    kind: str  # "mocap" | "plan" | "status" | "cmd" | "alive" | "truth" | "bridge_status" | "alive_bridge"
    name: str  # body, robot id, command target, or truth stream
    sender: str | None = None  # a command's operator, from its key

    @property
    def message_type(self) -> type[Message] | None:
        return _MESSAGE_FOR_KIND.get(self.kind)


_MESSAGE_FOR_KIND: dict[str, type[Message]] = {
    "mocap": Pose, "plan": Plan, "status": Status, "cmd": Command, "truth": Truth, "bridge_status": MocapStatus,
}


@functools.lru_cache(maxsize=4096)
def parse(key: str) -> ParsedKey:
    """Parse a concrete key of the fleet; raise KeyLayoutError if it is not one."""
    parts = str(key).split("/")
    if len(parts) < 4 or parts[0] != ROOT or not _ID.match(parts[1]):
        raise KeyLayoutError(f"{key!r} is not a scaffold key")
    fleet, rest = parts[1], parts[2:]
    shape = tuple(rest)
    sender = None
    if len(rest) == 2 and rest[0] in ("mocap", "truth"):
        kind, name = rest
    elif len(rest) == 3 and rest[0] == "cmd":
        kind, name, sender = rest
        if not _ID.match(sender):
            raise KeyLayoutError(f"{key!r}: sender {sender!r} is not a valid id")
    elif len(rest) == 3 and rest[0] == "robot" and rest[2] in ("plan", "status"):
        kind, name = rest[2], rest[1]
    elif len(rest) == 3 and rest[:2] == ["alive", "robot"]:
        kind, name = "alive", rest[2]
    elif len(rest) == 3 and rest[0] == "bridge" and rest[2] == "status":
        kind, name = "bridge_status", rest[1]
    elif len(rest) == 3 and rest[:2] == ["alive", "bridge"]:
        kind, name = "alive_bridge", rest[2]
    else:
        raise KeyLayoutError(f"{key!r}: unknown key layout {'/'.join(shape)!r}")
    if not _ID.match(name):
        raise KeyLayoutError(f"{key!r}: {name!r} is not a valid id")
    return ParsedKey(fleet, kind, name, sender)


def key_for(fleet: str, message: Message) -> str:
    """The key ``message`` travels on (its owner's; truth on the lab's "bodies" stream)."""
    if isinstance(message, Pose):
        return mocap(fleet, message.body)
    if isinstance(message, Plan):
        return plan(fleet, message.robot_id)
    if isinstance(message, Status):
        return status(fleet, message.robot_id)
    if isinstance(message, Command):
        return command(fleet, message.target, message.sender)
    if isinstance(message, MocapStatus):
        return bridge_status(fleet, message.bridge)
    if isinstance(message, Truth):
        return truth(fleet)
    raise KeyLayoutError(f"no key for a {type(message).__name__}")


def payload_matches_key(parsed: ParsedKey, message: Message) -> tuple[str, str] | None:
    """``(reason, why)`` if ``message`` may not travel on ``parsed``'s key, or None if it may."""
    want = parsed.message_type
    if want is None or not isinstance(message, want):
        return "key_mismatch", f"a {message.TYPE} message on a {parsed.kind} key"
    field = message.OWNER_FIELD
    if field is not None and getattr(message, field) != parsed.name:
        return "key_mismatch", f"key names {parsed.name!r} but the {message.TYPE} names {getattr(message, field)!r}"
    if isinstance(message, Command) and message.sender != parsed.sender:
        # The key's sender is the one the router checked against the certificate; the payload's is a claim.
        return "forged_sender", (f"the key is operator {parsed.sender!r}'s but the command claims sender "
                                 f"{message.sender!r}: not executed")
    return None
