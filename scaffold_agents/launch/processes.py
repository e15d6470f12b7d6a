"""Child OS processes of a launch: started in their own process group, logged to a
file each, watched, and stopped by PID (SIGINT, then SIGTERM, then SIGKILL) so
nothing is ever left behind."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Child:
    name: str
    args: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    expected_exit: bool = False
    started_at: float = field(default_factory=time.monotonic)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def returncode(self) -> int | None:
        return self.proc.poll() if self.proc else None

    def tail(self, lines: int = 8) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class ProcessGroup:
    """Starts children and guarantees their end."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.children: list[Child] = []
        log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, args: list[str], env: dict[str, str] | None = None) -> Child:
        child = Child(name, args, self.log_dir / f"{name}.log")
        log_file = open(child.log_path, "ab", buffering=0)
        full_env = dict(os.environ)
        full_env["PYTHONUNBUFFERED"] = "1"
        if env:
            full_env.update(env)
        child.proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT,
            start_new_session=True, env=full_env,
        )
        log_file.close()
        self.children.append(child)
        return child

    def died_unexpectedly(self) -> Child | None:
        for child in self.children:
            if not child.expected_exit and child.returncode() is not None:
                return child
        return None

    def stop(self, child: Child, timeout_s: float) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL to the child's group, each with part of the budget."""
        child.expected_exit = True
        if child.proc is None:
            return None
        for signum, share in ((signal.SIGINT, 0.6), (signal.SIGTERM, 0.3), (signal.SIGKILL, 0.1)):
            if child.proc.poll() is not None:
                break
            try:
                os.killpg(child.proc.pid, signum)
            except ProcessLookupError:
                break
            try:
                child.proc.wait(timeout=max(0.2, timeout_s * share))
            except subprocess.TimeoutExpired:
                continue
        try:
            return child.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            return None

    def stop_all(self, timeout_s: float = 5.0) -> None:
        for child in reversed(self.children):
            self.stop(child, timeout_s)


def scaffold_command(*args: str) -> list[str]:
    """The argv that runs ``scaffold ARGS`` with this interpreter."""
    return [sys.executable, "-m", "scaffold_agents.cli", *args]


def wait_tcp(host: str, port: int, timeout_s: float, child: Child | None = None) -> bool:
    """Wait until something accepts TCP connections at host:port."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if child is not None and child.returncode() is not None:
            return False
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def wait_crtp(host: str, port: int, timeout_s: float, child: Child | None = None) -> bool:
    """Wait until a (simulated) Crazyflie answers a CRTP null packet over UDP, as cflib's scan does."""
    deadline = time.monotonic() + timeout_s
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.1)
        while time.monotonic() < deadline:
            if child is not None and child.returncode() is not None:
                return False
            try:
                sock.sendto(b"\xff", (host, port))
                sock.recvfrom(64)
                return True
            except OSError:
                time.sleep(0.05)
    return False


def wait_log_line(child: Child, text: str, timeout_s: float) -> bool:
    """Wait until ``text`` appears in the child's log (its "ready" line)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if text in child.log_path.read_text(errors="replace"):
                return True
        except OSError:
            pass
        if child.returncode() is not None:
            return False
        time.sleep(0.05)
    return False
