"""CRTP over UDP: one socket per simulated Crazyflie, on the port of its URI.

cflib's UDP driver sends from an ephemeral port of a connected socket and
expects every reply at that address, one CRTP packet per datagram. So:

* every reply goes to the sender of the datagram it answers;
* streamed data (log blocks, console text) goes to the *link peer*: the
  sender of the latest well-formed, non-null datagram. A reconnecting client
  takes the link over with its first packet; garbage from elsewhere and scan
  probes do not steal it;
* while the link peer has been silent for ``PEER_TIMEOUT_S`` (cflib pings
  every 0.1 s once connected), streaming pauses: a client that went away is
  not flooded, and its log blocks resume if it comes back;
* malformed datagrams (empty, longer than 31 bytes, or rejected by the
  firmware) are counted and dropped; socket errors are counted and never
  stop the loop.

The sockets are non-blocking and registered with the lab's selector; the
lab calls :meth:`CrtpServer.receive` when one is readable and
:meth:`CrtpServer.flush` on every loop turn.
"""

from __future__ import annotations

import logging
import random
import selectors
import socket
from dataclasses import dataclass, field
from typing import Callable
from urllib.parse import urlparse

from cflib.crtp.crtpstack import CRTPPort

from scaffold_agents.errors import UserError
from scaffold_agents.sim import crtp
from scaffold_agents.sim.firmware import Crazyflie

log = logging.getLogger(__name__)

PEER_TIMEOUT_S = 1.0
RECEIVE_BUFFER = 64  # > 31, so an oversize datagram is seen as oversize
MAX_DATAGRAMS_PER_WAKE = 256


@dataclass
class LinkStats:
    received: int = 0
    malformed: int = 0
    sent: int = 0
    send_errors: int = 0
    receive_errors: int = 0
    peers_seen: int = 0
    lost: int = 0  # datagrams either way dropped by an injected link loss


@dataclass
class DroneLink:
    robot_id: str
    firmware: Crazyflie
    sock: socket.socket
    address: tuple[str, int]
    peer: tuple[str, int] | None = None
    last_heard: float = float("-inf")
    stats: LinkStats = field(default_factory=LinkStats)
    # An injected radio loss (sim/control.py): each datagram, either way, lost with this
    # probability until loss_until (lab time).
    loss: float = 0.0
    loss_until: float = float("inf")
    rng: random.Random = field(default_factory=lambda: random.Random(0))

    def lose(self, now: float) -> bool:
        """Whether the injected loss takes the datagram at hand (and counts it)."""
        if self.loss <= 0.0 or now >= self.loss_until or self.rng.random() >= self.loss:
            return False
        self.stats.lost += 1
        return True

    def send(self, datagram: bytes, to: tuple[str, int]) -> None:
        try:
            self.sock.sendto(datagram, to)
            self.stats.sent += 1
        except OSError:
            # ECONNREFUSED from an earlier ICMP, a full buffer, a peer that vanished: drop it.
            self.stats.send_errors += 1


class CrtpServer:
    def __init__(self, endpoints: list[tuple[str, str]], firmwares: list[Crazyflie],
                 selector: selectors.BaseSelector) -> None:
        """``endpoints`` is [(robot_id, uri)] in the order of ``firmwares``."""
        self.selector = selector
        self.links: list[DroneLink] = []
        try:
            for (robot_id, uri), firmware in zip(endpoints, firmwares, strict=True):
                parsed = urlparse(uri)
                host, port = parsed.hostname or "127.0.0.1", parsed.port
                if port is None:
                    raise UserError(f"robot {robot_id}: {uri!r} has no UDP port")
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    sock.bind((host, port))
                except OSError as exc:
                    sock.close()
                    raise UserError(f"robot {robot_id}: cannot listen on {host}:{port} ({exc.strerror}); "
                                    "is another simulated lab running?") from None
                sock.setblocking(False)
                link = DroneLink(robot_id, firmware, sock, (host, port))
                selector.register(sock, selectors.EVENT_READ, link)
                self.links.append(link)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for link in self.links:
            try:
                self.selector.unregister(link.sock)
            except (KeyError, ValueError):
                pass
            link.sock.close()
        self.links.clear()

    def receive(self, link: DroneLink, now: float, before_packet: Callable[[float], object]) -> None:
        """Handle the datagrams waiting on ``link``'s socket (at most MAX_DATAGRAMS_PER_WAKE)."""
        firmware = link.firmware
        for _ in range(MAX_DATAGRAMS_PER_WAKE):
            try:
                datagram, sender = link.sock.recvfrom(RECEIVE_BUFFER)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                link.stats.receive_errors += 1
                return
            link.stats.received += 1
            if link.lose(now):
                continue
            packet = crtp.decode(datagram)
            if packet is None:
                link.stats.malformed += 1
                continue
            before_packet(now)
            try:
                replies, well_formed = firmware.handle(packet, now)
            except Exception:  # a firmware bug must not take the lab down
                log.exception("robot %s: packet %r raised", link.robot_id, datagram[:32])
                link.stats.malformed += 1
                continue
            for reply in replies:
                if not link.lose(now):
                    link.send(reply, sender)
            if not well_formed:
                link.stats.malformed += 1
            elif not (packet.port == CRTPPort.LINKCTRL and packet.channel == 3):
                if link.peer != sender:
                    link.stats.peers_seen += 1
                    link.peer = sender
                link.last_heard = now
                firmware.streaming = True

    def flush(self, now: float) -> None:
        """Send each drone's pending log data and console text to its link peer."""
        for link in self.links:
            firmware = link.firmware
            live = link.peer is not None and now - link.last_heard < PEER_TIMEOUT_S
            firmware.streaming = live
            if not live:
                firmware.outbox.clear()
                continue
            assert link.peer is not None
            while firmware.outbox:
                datagram = firmware.outbox.popleft()
                if not link.lose(now):
                    link.send(datagram, link.peer)
