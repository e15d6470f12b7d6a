"""The console's web server: one page and its local assets, the fleet's state as JSON, the orders.

Starlette routes served by uvicorn on a thread of this process, bound to 127.0.0.1 by default.
Every asset is in ``static/`` beside this module: the page works with no internet.

    GET  /                 the page
    GET  /api/arena        what does not change: arena, obstacles, names (page_data.arena_json)
    GET  /api/view[?t=T]   the latest snapshot (page_data.snapshot_json); a replay's frame at Unix time T
    POST /api/command      an order: {"target", "action", "goal"?}; 200 {"sent"} or 400 {"error"}
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from pathlib import Path
from typing import Any, Callable, Protocol

import uvicorn
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from scaffold_agents.errors import UserError

STATIC = Path(__file__).resolve().parent / "static"
MAX_ORDER_BYTES = 4096
log = logging.getLogger("scaffold.console")


class ViewSource(Protocol):
    """Where the page's data comes from: a live fleet or a recorded run."""

    def arena(self) -> dict[str, Any]: ...

    def view(self, t: float | None = None) -> dict[str, Any]: ...


OrderHandler = Callable[[Any], str]


def _no_orders(body: Any) -> str:
    raise UserError("this console sends no orders (a recorded run, or started with --read-only)")


def make_app(source: ViewSource, order: OrderHandler | None = None) -> Starlette:
    """The console's routes over ``source``; ``order`` turns a POSTed body into a sent command."""
    send = order or _no_orders

    async def page(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def arena(request: Request) -> Response:
        return JSONResponse(source.arena())

    async def view(request: Request) -> Response:
        raw = request.query_params.get("t", "")
        try:
            t = float(raw) if raw else None
        except ValueError:
            return JSONResponse({"error": f"t={raw[:32]!r}: a time is a number of Unix seconds"}, status_code=400)
        if t is not None and not math.isfinite(t):
            return JSONResponse({"error": "t must be finite"}, status_code=400)
        return JSONResponse(source.view(t), headers={"Cache-Control": "no-store"})

    def command(body: bytes) -> Response:
        # A sync route: starlette runs it on its thread pool, so an order's repeats do not stall the views.
        if len(body) > MAX_ORDER_BYTES:
            return JSONResponse({"error": f"an order is at most {MAX_ORDER_BYTES} bytes"}, status_code=400)
        try:
            parsed = json.loads(body.decode("utf-8"))
            return JSONResponse({"sent": send(parsed)})
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            return JSONResponse({"error": f"an order is a JSON object: {exc}"}, status_code=400)
        except UserError as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)

    async def command_route(request: Request) -> Response:
        return await run_in_threadpool(command, await request.body())

    return Starlette(routes=[
        Route("/", page),
        Route("/api/arena", arena),
        Route("/api/view", view),
        Route("/api/command", command_route, methods=["POST"]),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ])


class WebServer:
    """uvicorn on a thread, as a context manager: ``with WebServer(app, port=8080) as server: ...``."""

    def __init__(self, app: Starlette, host: str = "127.0.0.1", port: int = 8080) -> None:
        config = uvicorn.Config(app, host=host, port=port, log_level="warning", access_log=False,
                                lifespan="off", ws="none")
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, name="scaffold-console-web", daemon=True)
        self.url = f"http://{host}:{port}/"

    def start(self, timeout_s: float = 10.0) -> "WebServer":
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise UserError(f"the console's web server did not start on {self.url} (port taken?)")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=5.0)

    def __enter__(self) -> "WebServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
