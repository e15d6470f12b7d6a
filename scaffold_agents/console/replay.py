"""The console's data from a recorded run: ``scaffold console --run RUN`` replays RUN/log.mcap.

The log is read once, in receive order, through the same FleetView a live console uses (each record
re-validated by record/run_data.decode_record, as the report does); every ``FRAME_PERIOD_S`` of log
time one snapshot is kept as the page's JSON. The page then asks for the frame at any time of the
run (play, pause, scrub) without the log being read again.
"""

from __future__ import annotations

import bisect
from pathlib import Path
from typing import Any

from scaffold_agents.console.fleet_view import POSE_INTERVAL_S, FleetView
from scaffold_agents.console.page_data import arena_json, snapshot_json
from scaffold_agents.errors import UserError
from scaffold_agents.record.mcap_log import LOG_NAME, LogRecord, read_log
from scaffold_agents.record.recorder import FLEET_COPY_NAME
from scaffold_agents.record.run_data import decode_record
from scaffold_agents.runtime import keys
from scaffold_agents.runtime.config import Fleet, load_fleet

FRAME_PERIOD_S = 0.1
_KINDS = ("mocap", "plan", "status")


def _wanted(record: LogRecord, last_pose: dict[str, float]) -> bool:
    """A pose, plan or status record; poses thinned per body as a live console takes them (not decoded)."""
    try:
        parsed = keys.parse(record.topic)
    except keys.KeyLayoutError:
        return False
    if parsed.kind not in _KINDS:
        return False
    if parsed.kind == "mocap":
        last = last_pose.get(parsed.name)
        if last is not None and 0 <= record.log_time - last < POSE_INTERVAL_S:
            return False
        last_pose[parsed.name] = record.log_time
    return True


class ReplaySource:
    """A :class:`~scaffold_agents.console.web.ViewSource` over a run's frames, every FRAME_PERIOD_S."""

    def __init__(self, run_dir: str | Path) -> None:
        run_dir = Path(run_dir)
        log_path, fleet_path = run_dir / LOG_NAME, run_dir / FLEET_COPY_NAME
        for path in (log_path, fleet_path):
            if not path.exists():
                raise UserError(f"--run {run_dir}: no {path.name} there (a folder written by scaffold launch)")
        self.fleet: Fleet = load_fleet(fleet_path)
        self.times: list[float] = []
        self.frames: list[dict[str, Any]] = []
        self._read(log_path)
        if not self.frames:
            raise UserError(f"--run {run_dir}: the log has no poses, plans or statuses to replay")

    def _read(self, log_path: Path) -> None:
        view = FleetView(self.fleet)
        last_pose: dict[str, float] = {}
        next_t: float | None = None
        for record in read_log(log_path):
            if not _wanted(record, last_pose):
                continue
            if next_t is None:
                next_t = record.log_time
            while record.log_time >= next_t:  # frames up to this record, before it is taken
                self._keep(view, next_t)
                next_t += FRAME_PERIOD_S
            message = decode_record(record)
            if message is not None:
                view.on_message(message)
        if next_t is not None:
            self._keep(view, next_t)

    def _keep(self, view: FleetView, t: float) -> None:
        if view.updates:
            self.times.append(t)
            self.frames.append(snapshot_json(view.snapshot(t)))

    def arena(self) -> dict[str, Any]:
        return {**arena_json(self.fleet), "live": False, "start": self.times[0], "end": self.times[-1],
                "frame_period_s": FRAME_PERIOD_S}

    def view(self, t: float | None = None) -> dict[str, Any]:
        """The last frame at or before ``t`` (the first frame before the run, the last after it)."""
        if t is None:
            return self.frames[0]
        k = bisect.bisect_right(self.times, t) - 1
        return self.frames[min(max(k, 0), len(self.frames) - 1)]
