"""The lab session's HTTP server: a FastAPI app around a :class:`~.session.LabSession` (docs/lab.md).

- ``POST /frames``: the tracker's frames (frames.parse_frames); 200 ``{"accepted": n}`` or 4xx ``{"error": reason}``;
- ``GET /command``: the coil driver's next command (play / hold / stop);
- ``GET /state``: status, estimated errors, tolerance, the current phase (JSON);
- ``GET /events``: server-sent events, the state whenever it changes (at most 5 per second);
- ``GET /dashboard``: what the dashboard draws; ``GET /``: the dashboard;
- ``POST /control/{start|pause|resume|abort}``.

*Decision:* FastAPI (Starlette) on uvicorn, and server-sent events rather than a WebSocket: the
updates flow one way, EventSource reconnects by itself, and nothing beyond the ASGI stack is
needed. Every request passes guard.Guard first (Host, Origin, JSON, the session token); bodies
are capped (guard.Limits, 413) while they are read. The page carries the session token (a meta
tag) when the request may read: so its buttons work, and only a page of this origin can read it.
"""

from __future__ import annotations

import asyncio
import html
import json
from importlib import resources
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import (
    FileResponse,
    HTMLResponse,
    JSONResponse,
    StreamingResponse,
)

from .frames import FrameError, parse_json, preview
from .guard import LOOPBACK, Guard, HostRule, Limits, bearer_token, check_token
from .session import LabSession

__all__ = ["create_app", "EVENT_INTERVAL_S"]

EVENT_INTERVAL_S = 0.2  # server-sent events: the state at most this often per client
_HEARTBEAT_S = 10.0
_STATIC = Path(str(resources.files("paddlebot.lab") / "static"))
#: the page holds the token: not cached, not framed by another page (clickjacking), no Referer with ?token=
_PAGE_HEADERS = {"Cache-Control": "no-store", "X-Frame-Options": "DENY", "Referrer-Policy": "no-referrer",
                 "Content-Security-Policy": "frame-ancestors 'none'", "X-Content-Type-Options": "nosniff"}


def _plotly_js() -> Path:
    import plotly

    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


async def read_body(request: Request, limit: int) -> bytes:
    """The request's body, or FrameError 413 once it passes ``limit`` bytes: refused on a Content-Length
    beyond it before any byte is read, and while it streams in otherwise (chunked)."""
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit:
        raise FrameError(413, f"the body is {int(declared)} bytes: at most {limit} (paddlebot lab --max-body-mb)")
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > limit:
            raise FrameError(413, f"the body passes {limit} bytes, the most a request may carry (paddlebot lab --max-body-mb)")
    return bytes(body)


def create_app(session: LabSession, token: str, extra_state: Any = None, *, bind_host: str = "127.0.0.1",
               allow_hosts: tuple[str, ...] = (), limits: Limits = Limits()) -> FastAPI:
    """The app; ``token``: the session token (every state-changing request; bound beyond the loopback
    every request but the page's); ``extra_state()``: more fields for GET /state (e.g. a simulation's
    true errors); ``bind_host``, ``allow_hosts``: the Host names accepted (guard.HostRule)."""
    app = FastAPI(title="paddlebot lab session", docs_url=None, redoc_url=None, openapi_url=None)
    open_reads = bind_host in LOOPBACK
    app.add_middleware(Guard, token=token, hosts=HostRule(bind_host, allow_hosts), open_reads=open_reads,
                       on_refuse=session.rejects.reject,
                       on_error=session.rejects.internal_error)

    def refuse(status: int, reason: str) -> JSONResponse:
        return JSONResponse({"error": reason}, status_code=status)

    def state() -> dict:
        st = session.state()
        if extra_state is not None:
            st.update(extra_state())
        return st

    @app.get("/", response_class=HTMLResponse)
    def page(request: Request) -> HTMLResponse:
        text = (_STATIC / "dashboard.html").read_text(encoding="utf-8")
        if open_reads or check_token(bearer_token(dict(request.scope["headers"]), request.scope["query_string"]), token):
            text = text.replace("</head>", f'<meta name="paddlebot-token" content="{html.escape(token)}">\n</head>', 1)
        return HTMLResponse(text, headers=_PAGE_HEADERS)

    @app.get("/static/dashboard.js")
    def script() -> FileResponse:
        return FileResponse(_STATIC / "dashboard.js", media_type="text/javascript")

    @app.get("/static/plotly.min.js")
    def plotly_js() -> FileResponse:
        return FileResponse(_plotly_js(), media_type="text/javascript")

    @app.post("/frames")
    async def frames(request: Request) -> JSONResponse:
        try:
            body = await read_body(request, limits.max_body_bytes)
        except FrameError as err:
            session.rejects.reject("POST /frames", err.status, err.reason)
            return refuse(err.status, err.reason)
        try:
            return JSONResponse(await asyncio.to_thread(session.post_frames, body, limits.max_rows))
        except FrameError as err:
            return refuse(err.status, err.reason)

    @app.get("/command")
    def command() -> dict:
        return session.command()

    @app.get("/state")
    def get_state() -> dict:
        return state()

    @app.get("/dashboard")
    def dashboard() -> dict:
        d = session.dashboard()
        if extra_state is not None:
            d["state"].update(extra_state())
        return d

    @app.post("/control/{action}")
    async def control(action: str, request: Request) -> JSONResponse:
        where, body = f"POST /control/{action[:40]}", b""
        try:  # a body is not needed: empty, or a JSON object (its keys are ignored)
            body = await read_body(request, limits.max_body_bytes)
            data = parse_json(body) if body.strip() else {}
            if not isinstance(data, dict):
                raise FrameError(422, f"the body is {preview(data)}: send an empty body or a JSON object")
        except FrameError as err:
            session.rejects.reject(where, err.status, err.reason, body)
            return refuse(err.status, err.reason)
        try:  # a 409 (not now) is the button pressed at the wrong time, not a bad request: not logged
            return JSONResponse(await asyncio.to_thread(session.control, action))
        except FrameError as err:
            return refuse(err.status, err.reason)

    @app.get("/events")
    async def events(request: Request) -> StreamingResponse:
        async def stream():
            seen, quiet = -1, 0.0
            while not await request.is_disconnected():
                if session.version != seen:
                    seen = session.version
                    quiet = 0.0
                    yield f"data: {json.dumps(state())}\n\n"
                elif quiet >= _HEARTBEAT_S:
                    quiet = 0.0
                    yield ": heartbeat\n\n"
                await asyncio.sleep(EVENT_INTERVAL_S)
                quiet += EVENT_INTERVAL_S

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

    return app
