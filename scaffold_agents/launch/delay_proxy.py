"""A user-space TCP delay proxy: a slow network between one robot's Zenoh client and the router.

The kernel here has no netem qdisc, so delay is injected where the bytes
flow: the robot connects to the proxy's listening port instead of the
router's, the proxy connects to the router, and every chunk of bytes read in
either direction is held for ``delay + U(-jitter, +jitter)`` (never less than
zero) before it is written on. A chunk is never released before the one read
before it, so the byte stream stays in order, as TCP requires; under a burst
the later chunks therefore wait a little longer than their own draw (the same
rule as the transport's ``Impairment``). Every message to and from that robot
is late by about ``delay``; a message from one delayed robot to another
crosses two links and is late by the sum.

Loss cannot be emulated here: dropping bytes from a TCP stream corrupts it
rather than losing a message, and TCP itself would retransmit anyway. Loss is
applied by the receiving side instead: ``scaffold robot --loss P`` subscribes
through ``transport.Impairment(loss=P)``, which drops whole samples.

Zenoh must not route around the proxy: the fleet's sessions run with gossip
and multicast scouting off and shared memory off, and the delayed robot is a
client of the router (the launcher's set-up), so its only link is this one.

One process serves any number of links (one asyncio loop)::

    python -m scaffold_agents.launch.delay_proxy \\
        --link 127.0.0.1:17447=127.0.0.1:7447,200,50 --link 17448=7447,100,0

``LISTEN=UPSTREAM,DELAY_MS[,JITTER_MS[,CONTROL_PORT]]``; each endpoint is
``[tcp/][HOST:]PORT`` (host 127.0.0.1 when omitted). The process prints one
``listening`` line per link on stderr once every port is bound, and stops on
SIGINT/SIGTERM.

A link with a CONTROL_PORT takes orders on 127.0.0.1:CONTROL_PORT (UDP, one JSON
object per datagram, runtime/control.py): ``{"op": "delay", "delay_ms": 300,
"jitter_ms": 0, "for_s": 5}`` gives the link that delay for that long from now
(a delay spike), then its own again. Chunks keep their order across the change:
when the delay drops, the chunks read after the spike wait behind the last one
read during it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import random
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from typing import Sequence

from scaffold_agents.runtime import control

READ_SIZE = 64 * 1024
# Chunks held per direction before the proxy stops reading (TCP back-pressure does the rest).
MAX_QUEUED_CHUNKS = 1024
UPSTREAM_CONNECT_TIMEOUT_S = 5.0


class LinkSpecError(ValueError):
    """A --link argument that does not parse."""


@dataclass(frozen=True)
class Link:
    """One proxied link: listen here, forward to upstream, ``delay_s`` +/- ``jitter_s`` each way."""

    listen_host: str
    listen_port: int
    upstream_host: str
    upstream_port: int
    delay_s: float = 0.0
    jitter_s: float = 0.0
    seed: int | None = None
    control_port: int | None = None

    def __post_init__(self) -> None:
        if not (self.delay_s >= 0 and self.jitter_s >= 0):
            raise LinkSpecError("delay and jitter must be non-negative")
        for port in (self.listen_port, self.upstream_port, self.control_port or 0):
            if not 0 <= port <= 65535:
                raise LinkSpecError(f"port {port} is out of range")

    @property
    def listen_endpoint(self) -> str:
        return f"tcp/{self.listen_host}:{self.listen_port}"

    def describe(self) -> str:
        control_text = f", control port {self.control_port}" if self.control_port is not None else ""
        return (f"{self.listen_host}:{self.listen_port} -> {self.upstream_host}:{self.upstream_port}, "
                f"{self.delay_s * 1e3:g} ms +/- {self.jitter_s * 1e3:g} ms each way{control_text}")


def parse_endpoint(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``tcp/HOST:PORT``, ``HOST:PORT`` or ``PORT`` -> (host, port)."""
    text = text.strip()
    if text.startswith("tcp/"):
        text = text[4:]
    elif "/" in text:
        raise LinkSpecError(f"{text!r}: only tcp endpoints can be proxied")
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = default_host, text
    host = host.strip("[]") or default_host
    try:
        number = int(port)
    except ValueError:
        raise LinkSpecError(f"{text!r}: the port must be a number") from None
    if not 0 <= number <= 65535:
        raise LinkSpecError(f"{text!r}: port out of range")
    return host, number


LINK_FORM = "LISTEN=UPSTREAM,DELAY_MS[,JITTER_MS[,CONTROL_PORT]]"


def parse_link(spec: str) -> Link:
    """``LISTEN=UPSTREAM,DELAY_MS[,JITTER_MS[,CONTROL_PORT]]`` -> Link."""
    listen, sep, rest = spec.partition("=")
    if not sep:
        raise LinkSpecError(f"{spec!r}: expected {LINK_FORM}")
    parts = rest.split(",")
    if not 2 <= len(parts) <= 4:
        raise LinkSpecError(f"{spec!r}: expected {LINK_FORM}")
    try:
        delay_ms = float(parts[1])
        jitter_ms = float(parts[2]) if len(parts) >= 3 else 0.0
    except ValueError:
        raise LinkSpecError(f"{spec!r}: delay and jitter are numbers of milliseconds") from None
    control_port = None
    if len(parts) == 4:
        if not parts[3].strip().isdigit():
            raise LinkSpecError(f"{spec!r}: the control port must be a number")
        control_port = int(parts[3])
    lh, lp = parse_endpoint(listen)
    uh, up = parse_endpoint(parts[0])
    return Link(lh, lp, uh, up, delay_ms / 1e3, jitter_ms / 1e3, control_port=control_port)


@dataclass
class LinkStats:
    connections: int = 0
    bytes_up: int = 0  # client -> upstream
    bytes_down: int = 0  # upstream -> client
    chunks: int = 0
    upstream_failures: int = 0


@dataclass
class _LinkState:
    link: Link
    rng: random.Random
    stats: LinkStats = field(default_factory=LinkStats)
    server: asyncio.base_events.Server | None = None
    control: asyncio.DatagramTransport | None = None
    # A delay spike ordered on the control port: (delay_s, jitter_s) until this loop time.
    spike: tuple[float, float] = (0.0, 0.0)
    spike_until: float = float("-inf")

    def delay_now(self, now: float) -> tuple[float, float]:
        """(delay_s, jitter_s) for a chunk read at loop time ``now``."""
        return self.spike if now < self.spike_until else (self.link.delay_s, self.link.jitter_s)

    @property
    def fixed_zero(self) -> bool:
        """No delay now and none can be ordered: the copy needs no queue."""
        return self.link.delay_s == 0 and self.link.jitter_s == 0 and self.link.control_port is None


class _ControlProtocol(asyncio.DatagramProtocol):
    """One link's control port: delay spikes (runtime/control.py); a bad order is refused, never raised."""

    def __init__(self, state: _LinkState) -> None:
        self.state = state
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        loop = asyncio.get_running_loop()
        try:
            request = control.decode(data)
            if request["op"] != "delay":
                raise control.ControlError(f"unknown op {request['op']!r} (delay)")
            delay_ms = control.number(request, "delay_ms", 0.0, 60_000.0)
            jitter_ms = control.number(request, "jitter_ms", 0.0, delay_ms) if "jitter_ms" in request else 0.0
            for_s = control.number(request, "for_s", 0.0, 3600.0)
            self.state.spike = (delay_ms / 1e3, jitter_ms / 1e3)
            self.state.spike_until = loop.time() + for_s
            print(f"delay_proxy: {self.state.link.listen_endpoint}: {delay_ms:g} ms +/- {jitter_ms:g} ms "
                  f"for {for_s:g} s from {time.time():.3f}", file=sys.stderr, flush=True)
            reply = control.answer(True, t=time.time(), until=time.time() + for_s)
        except control.ControlError as exc:
            reply = control.answer(False, error=str(exc))
        if self.transport is not None:
            self.transport.sendto(reply, addr)


def _nodelay(writer: asyncio.StreamWriter) -> None:
    sock = writer.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


async def _close(writer: asyncio.StreamWriter) -> None:
    writer.close()
    with contextlib.suppress(Exception):
        await writer.wait_closed()


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, state: _LinkState, upward: bool) -> None:
    """Copy one direction, each chunk held until its due time, in order."""
    stats, loop = state.stats, asyncio.get_running_loop()

    def count(size: int) -> None:
        stats.chunks += 1
        if upward:
            stats.bytes_up += size
        else:
            stats.bytes_down += size

    try:
        if state.fixed_zero:
            while data := await reader.read(READ_SIZE):
                count(len(data))
                writer.write(data)
                await writer.drain()
        else:
            queue: asyncio.Queue = asyncio.Queue(MAX_QUEUED_CHUNKS)

            async def release() -> None:
                while (item := await queue.get()) is not None:
                    due, data = item
                    wait = due - loop.time()
                    if wait > 0:
                        await asyncio.sleep(wait)
                    writer.write(data)
                    await writer.drain()

            releaser = asyncio.create_task(release())
            last_due = 0.0
            try:
                while data := await reader.read(READ_SIZE):
                    if releaser.done():  # the far side is gone: stop reading
                        break
                    count(len(data))
                    delay_s, jitter_s = state.delay_now(loop.time())
                    draw = delay_s + state.rng.uniform(-jitter_s, jitter_s)
                    last_due = max(last_due, loop.time() + max(0.0, draw))
                    await queue.put((last_due, data))
                await queue.put(None)
                await releaser
            finally:
                releaser.cancel()
        if writer.can_write_eof():
            writer.write_eof()
    except (ConnectionError, OSError, asyncio.IncompleteReadError):
        pass


async def _serve_connection(state: _LinkState, client_reader: asyncio.StreamReader,
                            client_writer: asyncio.StreamWriter) -> None:
    link = state.link
    _nodelay(client_writer)
    try:
        upstream_reader, upstream_writer = await asyncio.wait_for(
            asyncio.open_connection(link.upstream_host, link.upstream_port), UPSTREAM_CONNECT_TIMEOUT_S)
    except (OSError, asyncio.TimeoutError):
        # The router is not up (yet): refuse this connection; a zenoh client retries.
        state.stats.upstream_failures += 1
        await _close(client_writer)
        return
    _nodelay(upstream_writer)
    state.stats.connections += 1
    pipes = [asyncio.create_task(_pipe(client_reader, upstream_writer, state, upward=True)),
             asyncio.create_task(_pipe(upstream_reader, client_writer, state, upward=False))]
    try:
        _, pending = await asyncio.wait(pipes, return_when=asyncio.FIRST_COMPLETED)
        if pending:
            # One side finished: let the other deliver what it still holds, then cut it.
            await asyncio.wait(pending, timeout=link.delay_s + link.jitter_s + 1.0)
    finally:
        for pipe in pipes:
            pipe.cancel()
        await asyncio.gather(*pipes, return_exceptions=True)
        await _close(upstream_writer)
        await _close(client_writer)


class DelayProxy:
    """Serves every link on one asyncio loop.

    In a program with its own loop: ``await proxy.open()`` then ``await proxy.aclose()``.
    From plain threads (tests, the launcher in-process): ``proxy.start()`` runs the
    loop on a background thread and returns once every port is bound; ``proxy.stop()``.
    """

    def __init__(self, links: Sequence[Link]) -> None:
        if not links:
            raise LinkSpecError("at least one link is needed")
        self._states = [_LinkState(link, random.Random(link.seed)) for link in links]
        self._tasks: set[asyncio.Task] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stopped: asyncio.Event | None = None

    @property
    def links(self) -> list[Link]:
        return [s.link for s in self._states]

    def stats(self) -> dict[str, LinkStats]:
        return {s.link.listen_endpoint: s.stats for s in self._states}

    async def open(self) -> None:
        for state in self._states:
            def handler(r: asyncio.StreamReader, w: asyncio.StreamWriter, state: _LinkState = state) -> None:
                task = asyncio.ensure_future(_serve_connection(state, r, w))
                self._tasks.add(task)
                task.add_done_callback(self._tasks.discard)

            link = state.link
            try:
                state.server = await asyncio.start_server(handler, link.listen_host, link.listen_port,
                                                          reuse_address=True)
            except OSError as exc:
                await self.aclose()
                raise LinkSpecError(f"cannot listen on {link.listen_host}:{link.listen_port}: {exc}") from None
            if link.control_port is not None:
                try:
                    state.control, _ = await asyncio.get_running_loop().create_datagram_endpoint(
                        partial(_ControlProtocol, state), local_addr=(control.HOST, link.control_port))
                except OSError as exc:
                    await self.aclose()
                    raise LinkSpecError(f"cannot take the control port {link.control_port}: {exc}") from None

    async def aclose(self) -> None:
        for state in self._states:
            if state.server is not None:
                state.server.close()
            if state.control is not None:
                state.control.close()
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        for state in self._states:
            if state.server is not None:
                with contextlib.suppress(Exception):
                    await state.server.wait_closed()

    async def run_until(self, stopped: asyncio.Event) -> None:
        await self.open()
        try:
            await stopped.wait()
        finally:
            await self.aclose()

    # -- background-thread use -------------------------------------------

    def start(self, timeout_s: float = 5.0) -> "DelayProxy":
        ready = threading.Event()
        failure: list[BaseException] = []

        def main() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            self._stopped = stopped = asyncio.Event()

            async def body() -> None:
                try:
                    await self.open()
                except BaseException as exc:  # reported to start()'s caller
                    failure.append(exc)
                    ready.set()
                    return
                ready.set()
                await stopped.wait()
                await self.aclose()

            try:
                loop.run_until_complete(body())
            finally:
                loop.close()

        self._thread = threading.Thread(target=main, name="scaffold-delay-proxy", daemon=True)
        self._thread.start()
        if not ready.wait(timeout_s):
            raise RuntimeError("the delay proxy did not start")
        if failure:
            raise failure[0]
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stopped is not None and self._thread is not None:
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._stopped.set)
            self._thread.join(timeout=5.0)

    def __enter__(self) -> "DelayProxy":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m scaffold_agents.launch.delay_proxy",
        description="Delay every byte between Zenoh clients and their router: "
                    f"each --link {LINK_FORM} is one proxied TCP link.",
    )
    parser.add_argument("--link", action="append", required=True, metavar=LINK_FORM,
                        help="endpoints are [tcp/][HOST:]PORT (host 127.0.0.1 when omitted); repeatable")
    parser.add_argument("--seed", type=int, default=None, help="seed for the jitter draws (default: random)")
    args = parser.parse_args(argv)
    try:
        links = [parse_link(spec) for spec in args.link]
    except LinkSpecError as exc:
        parser.error(str(exc))
    if args.seed is not None:
        links = [Link(**{**link.__dict__, "seed": args.seed + i}) for i, link in enumerate(links)]
    proxy = DelayProxy(links)

    async def run() -> int:
        stopped = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stopped.set)
        try:
            await proxy.open()
        except LinkSpecError as exc:
            print(f"delay_proxy: error: {exc}", file=sys.stderr)
            return 2
        for link in links:
            print(f"delay_proxy: listening {link.describe()}", file=sys.stderr, flush=True)
        try:
            await stopped.wait()
        finally:
            await proxy.aclose()
        for endpoint, stats in proxy.stats().items():
            print(f"delay_proxy: {endpoint}: {stats.connections} connections, {stats.bytes_up} B up, "
                  f"{stats.bytes_down} B down", file=sys.stderr, flush=True)
        return 0

    return asyncio.run(run())


if __name__ == "__main__":
    sys.exit(main())
