"""Network namespaces as stand-in hosts: each robot process on its own "machine".

:class:`NamespaceLab` creates N Linux network namespaces (``ip netns``, from
iproute2; needs root), each joined to the root namespace by its own veth
pair on its own /24 subnet::

    root namespace                          namespace i
    <host_if> 10.S.i.1/24  <== veth ==>  <ns_if> 10.S.i.2/24, lo up

A process inside namespace i sees only its loopback and its veth end: it
reaches the root namespace at ``10.S.i.1`` (where the router or the lab
listens) and nothing else; there is no default route, so namespaces cannot
reach each other except through a process in the root namespace. ``S`` is
chosen so that no address on the machine is already in ``10.S.0.0/16``.

Names are unique per lab: namespaces ``<prefix>-<pid>-<token>-<i>``, veth
ends ``<prefix><token>h<i>`` / ``<prefix><token>n<i>``, and the root-side end
carries the alias ``scaffold-netns pid=<pid>``. :func:`cleanup_leftovers`
removes everything whose owning process is gone (a crashed test); it runs
before every new lab is created, and :meth:`NamespaceLab.teardown` removes the
lab's own. Creation holds a lock file so parallel labs get distinct subnets.
"""

from __future__ import annotations

import fcntl
import ipaddress
import json
import os
import re
import secrets
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from scaffold_agents.errors import UserError

DEFAULT_PREFIX = "scf"
ALIAS_MARK = "scaffold-netns pid="
LOCK_PATH = Path("/run/scaffold-netns.lock")
SUBNET_CANDIDATES = range(200, 255)  # 10.S.0.0/16
_NAME = re.compile(r"^(?P<prefix>[a-z]+)-(?P<pid>\d+)-(?P<token>[0-9a-f]{4})-(?P<index>\d+)$")


class NetnsError(UserError):
    """Namespaces cannot be created or used here."""


def _ip(*args: str, check: bool = True, timeout: float = 10.0) -> subprocess.CompletedProcess:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=timeout)
    if check and result.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)} failed: {result.stderr.strip() or result.returncode}")
    return result


def unavailable_reason() -> str | None:
    """Why namespaces cannot be used here (None when they can)."""
    if os.name != "posix" or not Path("/proc/self/ns/net").exists():
        return "not Linux: network namespaces are a Linux feature"
    if os.geteuid() != 0:
        return "not root: creating network namespaces and veth links needs root (run the tests as root)"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed: apt-get install iproute2"
    probe = f"{DEFAULT_PREFIX}probe{os.getpid()}"
    try:
        added = _ip("netns", "add", probe, check=False)
        if added.returncode != 0:
            return f"ip netns add is not permitted here: {added.stderr.strip()}"
        _ip("netns", "del", probe, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"ip netns does not work here: {exc}"
    return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _links() -> list[dict]:
    return json.loads(_ip("-j", "link", "show").stdout or "[]")


def _used_networks() -> list[ipaddress.IPv4Network]:
    used = []
    for entry in json.loads(_ip("-j", "addr", "show").stdout or "[]"):
        for info in entry.get("addr_info", []):
            if info.get("family") == "inet":
                used.append(ipaddress.IPv4Network(f"{info['local']}/{info.get('prefixlen', 32)}", strict=False))
    return used


def cleanup_leftovers(prefix: str = DEFAULT_PREFIX) -> list[str]:
    """Delete namespaces and veth links of this prefix whose owning process is gone; return their names."""
    removed: list[str] = []
    listing = _ip("netns", "list", check=False).stdout.splitlines()
    for line in listing:
        name = line.split()[0] if line.split() else ""
        match = _NAME.match(name)
        if match and match["prefix"] == prefix and not _pid_alive(int(match["pid"])):
            if _ip("netns", "del", name, check=False).returncode == 0:
                removed.append(name)
    for link in _links():
        alias = link.get("ifalias", "") or ""
        name = link.get("ifname", "")
        if name.startswith(prefix) and alias.startswith(ALIAS_MARK):
            try:
                owner = int(alias[len(ALIAS_MARK):])
            except ValueError:
                continue
            if not _pid_alive(owner) and _ip("link", "del", name, check=False).returncode == 0:
                removed.append(name)
    return removed


@dataclass(frozen=True)
class Namespace:
    """One stand-in host."""

    name: str
    index: int
    host_if: str
    ns_if: str
    host_ip: str  # the root namespace's address on this link: what processes inside connect to
    ns_ip: str  # this namespace's own address
    prefix_len: int = 24

    def command(self, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside this namespace."""
        return ["ip", "netns", "exec", self.name, *argv]


class NamespaceLab:
    """N namespaces joined to the root namespace; a context manager that always tears down.

    ``with NamespaceLab(2) as lab: lab.popen(0, [...])``
    """

    def __init__(self, count: int, prefix: str = DEFAULT_PREFIX) -> None:
        if not 1 <= count <= 200:
            raise ValueError("between 1 and 200 namespaces")
        if not re.fullmatch(r"[a-z]{1,5}", prefix):
            raise ValueError("the prefix is 1-5 lowercase letters (interface names are at most 15 characters)")
        self.count = count
        self.prefix = prefix
        self.token = secrets.token_hex(2)
        self.namespaces: list[Namespace] = []
        self._created_ns: list[str] = []
        self._created_links: list[str] = []

    def create(self) -> "NamespaceLab":
        reason = unavailable_reason()
        if reason is not None:
            raise NetnsError(reason)
        cleanup_leftovers(self.prefix)
        LOCK_PATH.parent.mkdir(parents=True, exist_ok=True)
        with open(LOCK_PATH, "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                self._create_locked()
            except BaseException:
                self.teardown()
                raise
        return self

    def _create_locked(self) -> None:
        used = _used_networks()
        for s in SUBNET_CANDIDATES:
            block = ipaddress.ip_network(f"10.{s}.0.0/16")
            if not any(block.overlaps(net) for net in used):
                break
        else:
            raise NetnsError("no free 10.S.0.0/16 block for the namespaces' links")
        pid = os.getpid()
        for i in range(self.count):
            name = f"{self.prefix}-{pid}-{self.token}-{i}"
            host_if, ns_if = f"{self.prefix}{self.token}h{i}", f"{self.prefix}{self.token}n{i}"
            host_ip, ns_ip = f"10.{s}.{i}.1", f"10.{s}.{i}.2"
            _ip("netns", "add", name)
            self._created_ns.append(name)
            _ip("link", "add", host_if, "type", "veth", "peer", "name", ns_if)
            self._created_links.append(host_if)
            _ip("link", "set", "dev", host_if, "alias", f"{ALIAS_MARK}{pid}")
            _ip("link", "set", ns_if, "netns", name)
            _ip("addr", "add", f"{host_ip}/24", "dev", host_if)
            _ip("link", "set", host_if, "up")
            _ip("-n", name, "addr", "add", f"{ns_ip}/24", "dev", ns_if)
            _ip("-n", name, "link", "set", ns_if, "up")
            _ip("-n", name, "link", "set", "lo", "up")
            self.namespaces.append(Namespace(name, i, host_if, ns_if, host_ip, ns_ip))

    def __getitem__(self, index: int) -> Namespace:
        return self.namespaces[index]

    def popen(self, index: int, argv: Sequence[str], **kwargs) -> subprocess.Popen:
        """Start ``argv`` inside namespace ``index`` (``ip netns exec`` execs it: the PID is the command's)."""
        return subprocess.Popen(self.namespaces[index].command(argv), **kwargs)

    def run(self, index: int, argv: Sequence[str], timeout: float = 30.0, **kwargs) -> subprocess.CompletedProcess:
        """Run ``argv`` inside namespace ``index`` to completion."""
        kwargs.setdefault("capture_output", True)
        kwargs.setdefault("text", True)
        return subprocess.run(self.namespaces[index].command(argv), timeout=timeout, **kwargs)

    def teardown(self) -> None:
        """Delete this lab's namespaces and links (idempotent; also after a partial create)."""
        for name in reversed(self._created_ns):
            _ip("netns", "del", name, check=False)
        present = {link.get("ifname") for link in _links()} if self._created_links else set()
        for host_if in self._created_links:
            if host_if in present:  # a veth whose peer never moved into its namespace
                _ip("link", "del", host_if, check=False)
        self._created_ns.clear()
        self._created_links.clear()
        self.namespaces = []

    def __enter__(self) -> "NamespaceLab":
        return self.create()

    def __exit__(self, *exc: object) -> None:
        self.teardown()
