"""The lab's fault-injection port (``[sim] control_port``; protocol: runtime/control.py).

Orders, one JSON object per datagram, each answered with the lab time it took effect::

    {"op": "occlude", "body": "cf1", "for_s": 0.5}     the mocap sees no cf1 for 0.5 s from now
    {"op": "crtp_loss", "robot": "cf1", "p": 0.1}      lose 10 % of cf1's CRTP datagrams, both ways
    {"op": "crtp_loss", "robot": "cf1", "p": 0.1, "for_s": 5}   ... for 5 s only
    {"op": "ping"}

They act on the same objects a real fault would (the mocap's capture, the radio's
datagrams), inside the lab's loop and under its lock. A bad order is refused with a
reason; nothing a datagram holds can raise into the loop.
"""

from __future__ import annotations

import logging
from typing import Any

from scaffold_agents.errors import UserError
from scaffold_agents.runtime import control
from scaffold_agents.sim.mocap import MocapSystem
from scaffold_agents.sim.udp_server import CrtpServer

log = logging.getLogger(__name__)

MAX_FOR_S = 3600.0
MAX_REQUESTS_PER_WAKE = 64


class LabControl:
    def __init__(self, port: int, mocap: MocapSystem, server: CrtpServer) -> None:
        self.mocap = mocap
        self.server = server
        try:
            self.sock = control.bind(port)
        except OSError as exc:
            raise UserError(f"the lab's control port 127.0.0.1:{port} is taken ({exc.strerror})") from None
        self.applied: list[dict[str, Any]] = []

    def _apply(self, request: dict[str, Any], now: float) -> dict[str, Any]:
        op = request["op"]
        if op == "ping":
            return {}
        if op == "occlude":
            body = request.get("body")
            if body not in self.mocap.body_ids:
                raise control.ControlError(f"no body {body!r} in the lab ({', '.join(self.mocap.body_ids)})")
            for_s = control.number(request, "for_s", 0.0, MAX_FOR_S)
            self.mocap.occlude(body, now, now + for_s)
            return {"body": body, "until": now + for_s}
        if op == "crtp_loss":
            robot = request.get("robot")
            link = next((link for link in self.server.links if link.robot_id == robot), None)
            if link is None:
                raise control.ControlError(f"no simulated Crazyflie {robot!r} in the lab")
            link.loss = control.number(request, "p", 0.0, 0.99)
            until = now + control.number(request, "for_s", 0.0, MAX_FOR_S) if "for_s" in request else float("inf")
            link.loss_until = until
            return {"robot": robot, "p": link.loss}
        raise control.ControlError(f"unknown op {op!r} (occlude, crtp_loss, ping)")

    def handle(self, now: float) -> None:
        """Carry out the orders waiting on the socket (called in the lab's loop, under its lock)."""
        for _ in range(MAX_REQUESTS_PER_WAKE):
            try:
                datagram, sender = self.sock.recvfrom(control.MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            try:
                request = control.decode(datagram)
                reply = control.answer(True, t=now, **self._apply(request, now))
                self.applied.append({"t": now, **request})
                log.warning("fault injected at %.3f: %s", now, request)
            except control.ControlError as exc:
                reply = control.answer(False, error=str(exc))
            try:
                self.sock.sendto(reply, sender)
            except OSError:
                pass

    def close(self) -> None:
        self.sock.close()
