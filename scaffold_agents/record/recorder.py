"""The flight recorder: every valid message of one fleet, with its receive time, into MCAP.

Zenoh delivers samples on its own threads; the transport decodes and validates
them there (invalid ones are counted per reason and never reach us), and the
recorder's handler only enqueues the message (the transport already stamped
its receive time). One writer thread turns messages into JSON,
writes them to the log and, every ``flush_period_s``, closes the chunk and
writes the running totals (rejections among them), so a killed recorder
leaves a file readable up to its last second.

Beside the fleet's own channels it writes Foxglove's 3D scene of them (record/foxglove_log.py).

Use it as a library::

    with Recorder("deploy/paper.toml", "runs/2024-01-01") as recorder:
        recorder.wait(60.0)

or as a process: ``scaffold record --fleet F --out RUN_DIR [--duration S]``
(stops cleanly on SIGINT/SIGTERM, which is what the launcher sends).
"""

from __future__ import annotations

import logging
import os
import queue
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from scaffold_agents.errors import UserError
from scaffold_agents.record.foxglove_log import SceneLog
from scaffold_agents.record.mcap_log import LOG_NAME, LogWriter
from scaffold_agents.runtime import keys
from scaffold_agents.runtime.config import Fleet, load_fleet
from scaffold_agents.runtime.transport import Received, Subscription, Transport

log = logging.getLogger("scaffold.record")

FLEET_COPY_NAME = "fleet.toml"


@dataclass(frozen=True)
class RecordingSummary:
    path: Path
    received: int
    written: int
    dropped: int
    rejected: dict[str, int]
    channels: int
    duration_s: float
    cpu_s: float

    @property
    def cpu_fraction(self) -> float:
        """CPU time per wall-clock second (1.0 = one core busy)."""
        return self.cpu_s / self.duration_s if self.duration_s > 0 else 0.0


class Recorder:
    """Records ``scaffold/<fleet>/**`` and the robots' liveliness into ``out_dir/log.mcap``.

    ``transport``: an open Transport to record through (the caller keeps
    owning it); otherwise the recorder opens one from the fleet file's
    ``[zenoh]`` table, with ``mode``/``connect``/``listen`` overriding it.
    """

    def __init__(
        self,
        fleet_file: str | Path,
        out_dir: str | Path,
        *,
        transport: Transport | None = None,
        mode: str | None = None,
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        flush_period_s: float = 1.0,
        max_queue: int = 200_000,
        foxglove_scene: bool = True,
    ) -> None:
        self.fleet_file = Path(fleet_file)
        self.fleet: Fleet = load_fleet(self.fleet_file)
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / LOG_NAME
        self._given_transport = transport
        self._open_args = dict(mode=mode, connect=connect, listen=listen)
        self.flush_period_s = flush_period_s
        self.max_queue = max_queue
        self.foxglove_scene = foxglove_scene  # also write Foxglove's 3D scene (record/foxglove_log.py)
        self._scene: SceneLog | None = None
        self.transport: Transport | None = None
        self._subscription: Subscription | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._writer: LogWriter | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._accepting = False
        self.dropped = 0
        self._started_wall = 0.0
        self._started_cpu = 0.0
        self._summary: RecordingSummary | None = None
        self.error: BaseException | None = None

    @property
    def messages_written(self) -> int:
        return self._writer.messages_written if self._writer is not None else 0

    # -- life cycle -------------------------------------------------------

    def start(self) -> "Recorder":
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create the run folder {self.out_dir}: {exc}") from None
        copy = self.out_dir / FLEET_COPY_NAME
        if copy.resolve() != self.fleet_file.resolve():
            shutil.copyfile(self.fleet_file, copy)
        self._started_wall = time.time()
        self._started_cpu = time.process_time()
        self._writer = LogWriter(self.path)
        self._writer.attach(FLEET_COPY_NAME, self.fleet_file.read_bytes(), self._started_wall)
        self._writer.metadata("scaffold.run", {
            "fleet": self.fleet.name, "fleet_file": str(self.fleet_file), "started_at": repr(self._started_wall),
        })
        self._writer.flush()
        self._scene = SceneLog(self.fleet, self._writer) if self.foxglove_scene else None
        self._thread = threading.Thread(target=self._write_loop, name="scaffold-recorder", daemon=True)
        self._thread.start()
        open_args: dict[str, Any] = {"identity": os.environ.get("SCAFFOLD_IDENTITY") or "recorder", **self._open_args}
        self.transport = self._given_transport or Transport.open(self.fleet.zenoh, **open_args)
        self._accepting = True
        self._subscription = self.transport.subscribe(keys.everything(self.fleet.name), self._on_message)
        self.transport.watch_liveliness(keys.alive_all(self.fleet.name), self._on_liveliness)
        return self

    def wait(self, duration_s: float | None = None, stop: threading.Event | None = None) -> None:
        """Block until ``duration_s`` has passed, ``stop`` is set, or the writer failed."""
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set() and (stop is None or not stop.is_set()):
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return
            if stop is not None:
                stop.wait(0.2 if remaining is None else min(0.2, remaining))
            else:
                self._stop.wait(0.2 if remaining is None else min(0.2, remaining))

    def stop(self) -> RecordingSummary:
        """Stop listening, write everything received, finish the file (idempotent)."""
        if self._summary is not None:
            return self._summary
        self._accepting = False
        if self._subscription is not None:
            self._subscription.close()
        if self.transport is not None and self._given_transport is None:
            self.transport.close()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30.0)
        rejected = self.transport.rejections.snapshot() if self.transport is not None else {}
        writer = self._writer
        wall = time.time() - self._started_wall
        cpu = time.process_time() - self._started_cpu
        written = writer.messages_written if writer is not None else 0
        if writer is not None:
            try:
                writer.metadata("scaffold.recording", {
                    "received": written + self.dropped, "written": written, "dropped": self.dropped,
                    "duration_s": f"{wall:.3f}", "cpu_s": f"{cpu:.3f}",
                    **{f"rejected.{reason}": n for reason, n in rejected.items()},
                })
            finally:
                writer.close()
        self._summary = RecordingSummary(
            path=self.path, received=written + self.dropped, written=written, dropped=self.dropped,
            rejected=rejected, channels=writer.channel_count if writer is not None else 0, duration_s=wall, cpu_s=cpu,
        )
        return self._summary

    def __enter__(self) -> "Recorder":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- zenoh threads ----------------------------------------------------

    def _on_message(self, received: Received) -> None:
        if not self._accepting:
            return
        # A writer that fell far behind must not eat the machine's memory; count what it loses.
        if self._queue.qsize() >= self.max_queue:
            self.dropped += 1
            return
        self._queue.put(received)

    def _on_liveliness(self, key: str, alive: bool) -> None:
        if self._accepting:
            self._queue.put((key, alive, time.time()))

    # -- writer thread ----------------------------------------------------

    def _write_one(self, writer: LogWriter, item: object) -> None:
        if isinstance(item, Received):
            writer.write_message(item.key, item.message, item.received_at)
            if self._scene is not None:
                self._add_to_scene(self._scene, item)
        else:
            key, alive, t = cast("tuple[str, bool, float]", item)
            writer.write_liveliness(key, alive, t)

    def _add_to_scene(self, scene: SceneLog, item: Received) -> None:
        # The scene is a view of the log: if drawing it fails, the flight log goes on without it.
        try:
            scene.add(item.message, item.received_at)
        except Exception:
            log.exception("the Foxglove scene failed; the log goes on without it")
            self._scene = None

    def _write_stats(self, writer: LogWriter) -> None:
        rejected = self.transport.rejections.snapshot() if self.transport is not None else {}
        writer.write_stats(time.time(), received=writer.messages_written + self._queue.qsize() + self.dropped,
                           written=writer.messages_written,
                           dropped=self.dropped, rejected=rejected,
                           cpu_s=time.process_time() - self._started_cpu)

    def _write_loop(self) -> None:
        writer = self._writer
        assert writer is not None
        next_flush = time.monotonic() + self.flush_period_s
        try:
            while True:
                timeout = max(0.0, next_flush - time.monotonic())
                try:
                    item = self._queue.get(timeout=min(timeout, 0.1) if not self._stop.is_set() else 0.0)
                    self._write_one(writer, item)
                    # Drain what has piled up, but come back to flush on time under sustained load.
                    for _ in range(5000):
                        self._write_one(writer, self._queue.get_nowait())
                except queue.Empty:
                    pass
                if self._stop.is_set() and self._queue.empty():
                    self._write_stats(writer)
                    return
                if time.monotonic() >= next_flush:
                    self._write_stats(writer)
                    writer.flush()
                    next_flush = time.monotonic() + self.flush_period_s
        except BaseException as exc:  # a full disk must stop the recording loudly, not hang it
            self.error = exc
            log.exception("the recorder's writer failed")
            self._stop.set()
