"""``scaffold launch`` driven from outside, as a child process: what fault tests and
``scaffold bench faults`` need to act on a running fleet.

:class:`LaunchChild` starts the launcher in its own session, collects its progress
lines (stderr) as they come, finds the launch's own children by their command line
(every one of them names the run folder) and stops it by its PID, never by name.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from scaffold_agents.runtime.child_process import stop_group


def processes_matching(marker: str, exclude: int | None = None) -> list[tuple[int, str]]:
    """(pid, command line) of every process whose command line contains ``marker``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) in (os.getpid(), exclude):
            continue
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmdline:
            found.append((int(entry), cmdline))
    return found


class LaunchChild:
    """``scaffold launch --fleet FLEET --out OUT --json`` as a child process.

    ``lines`` holds its progress lines with the monotonic time each was read.
    """

    def __init__(self, fleet: Path, out: Path, timeout_s: float, extra: list[str] | None = None) -> None:
        self.out = out
        self.lines: list[str] = []
        self.line_times: list[float] = []
        self._lock = threading.Lock()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "scaffold_agents.cli", "launch", "--fleet", str(fleet), "--out", str(out),
             "--timeout", f"{timeout_s:g}", "--json", *(extra or [])],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
            start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None  # opened with stderr=PIPE
        for line in self.proc.stderr:
            with self._lock:
                self.lines.append(line.rstrip())
                self.line_times.append(time.monotonic())

    def find_line(self, text: str) -> str | None:
        with self._lock:
            return next((line for line in self.lines if text in line), None)

    def wait_line(self, text: str, timeout_s: float) -> str:
        """The first progress line holding ``text``; AssertionError if none comes in time."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.proc.poll() is None:
            found = self.find_line(text)
            if found is not None:
                return found
            time.sleep(0.05)
        found = self.find_line(text)
        if found is not None:
            return found
        raise AssertionError(f"no progress line with {text!r} in {timeout_s:g} s:\n" + "\n".join(self.lines[-30:]))

    def pid_of(self, *markers: str) -> int:
        """The PID of the launch's child whose command line holds every marker."""
        for pid, cmdline in processes_matching(str(self.out), exclude=self.proc.pid):
            if all(marker in cmdline for marker in markers):
                return pid
        raise AssertionError(f"no process of {self.out} with {markers}")

    def result(self, timeout_s: float = 200) -> dict:
        """The launch's last stdout line (metrics.json plus its outcome), once it has ended."""
        try:
            # Not communicate(): it would read stderr too, racing the reader thread for the
            # progress lines. stdout is one JSON line, so the child never blocks on it.
            self.proc.wait(timeout=timeout_s)
            assert self.proc.stdout is not None  # opened with stdout=PIPE
            stdout = self.proc.stdout.read()
        finally:
            self.close()
        if not stdout.strip():
            raise AssertionError("the launch printed no result:\n" + "\n".join(self.lines[-40:]))
        return json.loads(stdout.strip().splitlines()[-1])

    def close(self) -> None:
        """Stop the launch if it still runs (SIGINT to its group: it stops its own children by PID)."""
        if self.proc.poll() is None:
            stop_group(self.proc, signal.SIGINT, 30.0)
        self._reader.join(timeout=5)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None and not stream.closed:
                try:
                    stream.close()
                except OSError:
                    pass
