"""The lab session's HTTP server: a FastAPI app around a :class:`~.session.LabSession` (docs/lab.md).

- ``POST /frames``: the tracker's frames (frames.parse_frames); 200 ``{"accepted": n}`` or 4xx ``{"error": reason}``;
- ``GET /command``: the coil driver's next command (play / hold / stop);
- ``GET /state``: status, estimated errors, tolerance, the current phase (JSON);
- ``GET /events``: server-sent events, the state whenever it changes (at most 5 per second);
- ``GET /dashboard``: what the dashboard draws; ``GET /``: the dashboard;
- ``POST /control/{start|pause|resume|abort}``.

*Decision:* FastAPI (Starlette) on uvicorn, and server-sent events rather than a WebSocket: the
updates flow one way, EventSource reconnects by itself, and nothing beyond the ASGI stack is
needed. With a token (the server bound beyond the loopback) every endpoint but the page and its
scripts needs ``Authorization: Bearer TOKEN`` or ``?token=TOKEN``.
"""

from __future__ import annotations

import asyncio
import hmac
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

from .frames import FrameError
from .session import LabSession

__all__ = ["create_app", "EVENT_INTERVAL_S"]

EVENT_INTERVAL_S = 0.2  # server-sent events: the state at most this often per client
_HEARTBEAT_S = 10.0
_STATIC = Path(str(resources.files("paddlebot.lab") / "static"))


def _plotly_js() -> Path:
    import plotly

    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


def create_app(session: LabSession, token: str | None = None, extra_state: Any = None) -> FastAPI:
    """The app; ``token``: required on the API (None: none, the loopback default); ``extra_state()``:
    more fields for GET /state (e.g. a simulation's true errors)."""
    app = FastAPI(title="paddlebot lab session", docs_url=None, redoc_url=None)

    def authorized(request: Request) -> bool:
        if token is None:
            return True
        given = request.query_params.get("token") or request.headers.get("authorization", "").removeprefix("Bearer ").strip()
        return hmac.compare_digest(given.encode(), token.encode())

    def refuse(status: int, reason: str) -> JSONResponse:
        return JSONResponse({"error": reason}, status_code=status)

    def state() -> dict:
        st = session.state()
        if extra_state is not None:
            st.update(extra_state())
        return st

    @app.middleware("http")
    async def _token(request: Request, call_next):
        if request.url.path not in ("/", "/static/dashboard.js", "/static/plotly.min.js") and not authorized(request):
            return refuse(401, "a token is required: Authorization: Bearer TOKEN or ?token=TOKEN (printed at the start)")
        return await call_next(request)

    @app.get("/", response_class=HTMLResponse)
    def page() -> FileResponse:
        return FileResponse(_STATIC / "dashboard.html", media_type="text/html")

    @app.get("/static/dashboard.js")
    def script() -> FileResponse:
        return FileResponse(_STATIC / "dashboard.js", media_type="text/javascript")

    @app.get("/static/plotly.min.js")
    def plotly_js() -> FileResponse:
        return FileResponse(_plotly_js(), media_type="text/javascript")

    @app.post("/frames")
    async def frames(request: Request) -> JSONResponse:
        body = await request.body()
        try:
            return JSONResponse(await asyncio.to_thread(session.post_frames, body))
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
    def control(action: str) -> JSONResponse:
        try:
            return JSONResponse(session.control(action))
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
