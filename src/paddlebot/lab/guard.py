"""Who may ask the lab server what: the checks every request passes before the API sees it (docs/lab.md, Security).

- **Host**, on every request (GET too): it must name this server (the loopback names, the bound
  address, ``--allow-host`` names; bound beyond the loopback also an IP literal or this machine's
  name). A page on ``evil.example`` whose name the attacker re-points at 127.0.0.1 (DNS rebinding)
  sends ``Host: evil.example``: 403 (not 421, which browsers retry).
- **State-changing requests** (every method but GET and HEAD): an ``Origin``, when sent, equal to
  the server's own (``http://`` + Host), and a ``Sec-Fetch-Site``, when sent, ``same-origin`` or
  ``none`` (403); ``Content-Type: application/json`` (415: a cross-origin page can post a form or a
  ``text/plain`` body without asking, never JSON); the session token (401).
- **Reads** need the token too when the server is bound beyond the loopback, except the page and
  its static files.
- The token: ``Authorization: Bearer TOKEN`` (the scheme case-insensitive, RFC 7235) or
  ``?token=TOKEN`` (EventSource cannot send a header).
- **An internal error** (a bug) is a 500 with one line; its traceback goes to the session's
  bounded server_errors.log (rejects.RejectLog), never to stderr.

Every refusal is counted and logged (bounded) through ``on_refuse``.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import socket
from dataclasses import dataclass
from typing import Any, Callable, Iterable
from urllib.parse import parse_qs

from starlette.responses import JSONResponse

from .frames import MAX_ROWS

__all__ = ["Guard", "Limits", "HostRule", "LOOPBACK", "MAX_BODY_BYTES", "bearer_token", "check_token"]

LOOPBACK = ("127.0.0.1", "localhost", "::1")
_WILDCARD = ("0.0.0.0", "::", "")
#: The largest request body (413 beyond; `paddlebot lab --max-body-mb`): 10,000 rows of ~140 bytes fit.
MAX_BODY_BYTES = 2_000_000
_SAFE = ("GET", "HEAD")


@dataclass(frozen=True)
class Limits:
    """What one request may carry (413 beyond): its body (bytes) and a POST /frames' rows."""

    max_body_bytes: int = MAX_BODY_BYTES
    max_rows: int = MAX_ROWS


class HostRule:
    """The Host names that name this server, for a server bound to ``bind_host`` (module docstring)."""

    def __init__(self, bind_host: str, allow: Iterable[str] = ()) -> None:
        self.names = {"localhost", "127.0.0.1", "::1"} | {_bare(h) for h in allow}
        self.ip_literals = bind_host not in LOOPBACK  # an IP literal cannot be re-pointed by DNS
        if bind_host in _WILDCARD:
            self.names |= {socket.gethostname().lower(), socket.getfqdn().lower()}
        else:
            self.names.add(_bare(bind_host))

    def allows(self, host_header: str) -> bool:
        name = _bare(_without_port(host_header))
        if name in self.names:
            return True
        if not self.ip_literals:
            return False
        try:
            ipaddress.ip_address(name)
        except ValueError:
            return False
        return True


def _without_port(host: str) -> str:
    if host.startswith("["):
        return host[1:host.find("]")] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def _bare(name: str) -> str:
    return name.strip().strip("[]").rstrip(".").lower()


def bearer_token(headers: dict[bytes, bytes], query_string: bytes) -> str | None:
    """The token a request gives: ``Authorization: Bearer T`` (scheme in any case) or ``?token=T``."""
    auth = headers.get(b"authorization")
    if auth is not None:
        parts = auth.decode("latin-1").split(None, 1)
        if len(parts) == 2 and parts[0].lower() == "bearer":
            return parts[1].strip()
    given = parse_qs(query_string.decode("latin-1")).get("token")
    return given[0] if given else None


def check_token(given: str | None, token: str) -> bool:
    return given is not None and hmac.compare_digest(given.encode("utf-8", "replace"), token.encode())


def _is_page(path: str) -> bool:
    return path in ("/", "/favicon.ico") or path.startswith("/static/")


def _shown(value: str) -> str:
    return json.dumps(value[:60] + ("..." if len(value) > 60 else ""))


class Guard:
    """ASGI middleware: the checks of the module docstring, then the app; a refusal is
    ``on_refuse(where, status, reason)`` and a 4xx ``{"error": reason}``; an exception escaping the app
    is ``on_error(where, exception) -> reason`` and a 500 with that line."""

    def __init__(self, app: Any, *, token: str, hosts: HostRule, open_reads: bool,
                 on_refuse: Callable[[str, int, str], None], on_error: Callable[[str, BaseException], str]) -> None:
        self.app, self.token, self.hosts, self.open_reads = app, token, hosts, open_reads
        self.on_refuse, self.on_error = on_refuse, on_error

    def refusal(self, scope: dict) -> tuple[int, str] | None:
        """(status, reason) when the request is refused, None when it may go on."""
        headers = dict(scope["headers"])  # a repeated header: its last value (a browser sends each once)
        host = headers.get(b"host", b"").decode("latin-1")
        if not host:
            return 400, "no Host header"
        if not self.hosts.allows(host):
            names = ", ".join(sorted(self.hosts.names))
            return 403, f"Host {_shown(host)} does not name this server (its names: {names}; --allow-host NAME adds one)"
        method, path = scope["method"], scope["path"]
        given = bearer_token(headers, scope.get("query_string", b""))
        if method in _SAFE:
            if self.open_reads or _is_page(path) or check_token(given, self.token):
                return None
            return 401, "a token is required: Authorization: Bearer TOKEN or ?token=TOKEN (printed at the start)"
        origin = headers.get(b"origin", b"").decode("latin-1")
        if origin and origin.lower() not in (f"http://{host}".lower(), f"https://{host}".lower()):
            return 403, f"Origin {_shown(origin)} is not this server's (http://{host}): cross-origin requests are refused"
        site = headers.get(b"sec-fetch-site")
        if site is not None and site.decode("latin-1").lower() not in ("same-origin", "none"):
            return 403, f"Sec-Fetch-Site {_shown(site.decode('latin-1'))}: cross-site requests are refused"
        media = headers.get(b"content-type", b"").decode("latin-1").split(";")[0].strip().lower()
        if media != "application/json":
            return 415, f"Content-Type {_shown(media) if media else 'missing'}: send Content-Type: application/json"
        if not check_token(given, self.token):
            return 401, ("a token is required: Authorization: Bearer TOKEN (printed at the start; the dashboard "
                         "page has it)")
        return None

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        where = f"{scope['method']} {scope['path'][:80]}"
        refused = self.refusal(scope)
        if refused is not None:
            status, reason = refused
            self.on_refuse(where, status, reason)
            await JSONResponse({"error": reason}, status_code=status)(scope, receive, send)
            return
        started = False

        async def tracked(message: dict) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, tracked)
        except Exception as err:  # noqa: BLE001 - a bug: one line to the client, the traceback to the log
            reason = self.on_error(where, err)
            if not started:
                await JSONResponse({"error": reason}, status_code=500)(scope, receive, send)
