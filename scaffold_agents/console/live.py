"""The console's data from a running fleet: a :class:`FleetView` fed by one zenoh session."""

from __future__ import annotations

import time
from typing import Any

from scaffold_agents.console.fleet_view import FleetView
from scaffold_agents.console.page_data import arena_json, snapshot_json
from scaffold_agents.runtime.config import Fleet


class LiveSource:
    """A :class:`~scaffold_agents.console.web.ViewSource` over the fleet's latest messages."""

    def __init__(self, fleet: Fleet, view: FleetView) -> None:
        self._arena = arena_json(fleet)
        self._view = view
        self.views_served = 0

    def arena(self) -> dict[str, Any]:
        return {**self._arena, "live": True}

    def view(self, t: float | None = None) -> dict[str, Any]:
        """The fleet now (a live console has no past: ``t`` is not used)."""
        self.views_served += 1
        return snapshot_json(self._view.snapshot(time.time()))
