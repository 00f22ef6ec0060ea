"""ASGI middleware of the API: the request id and the Host check (the body: service.api.body)."""
from __future__ import annotations

import json
import uuid
from typing import Any

from service.errors import error_dict


_REQUEST_ID_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")


class RequestId:
    """Give every request an id (the client's ``X-Request-ID`` when it is 1..64 of [A-Za-z0-9-_.],
    else a new one) in ``request.state.request_id`` and the response's ``X-Request-ID`` header;
    the server log names it with every internal error."""

    def __init__(self, app: Any):
        self.app = app

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        given = dict(scope.get("headers", ())).get(b"x-request-id", b"").decode("latin-1")
        rid = given if 0 < len(given) <= 64 and set(given) <= _REQUEST_ID_CHARS else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = rid

        async def send_with_id(msg: dict) -> None:
            if msg["type"] == "http.response.start":
                msg = {**msg, "headers": [*msg.get("headers", ()), (b"x-request-id", rid.encode())]}
            await send(msg)

        await self.app(scope, receive, send_with_id)


def host_name(host: str) -> str:
    """The name in a Host header or an origin's authority, without the port and brackets, lower case."""
    h = host.strip().lower()
    if h.startswith("["):
        return h[1:h.find("]")] if "]" in h else h[1:]
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


class HostGuard:
    """Refuse a request whose Host header does not name this server (``allowed``: names, ``*``
    for any) with 400 ``invalid_host``: a page on another site that rebinds its DNS name to this
    server's address cannot talk to it. (The Origin and Content-Type of state-changing requests
    are checked after routing: service.api.deps.same_site.)"""

    def __init__(self, app: Any, allowed: tuple[str, ...]):
        self.app = app
        self.any_host = "*" in allowed
        self.allowed = frozenset(host_name(h) for h in allowed)

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] == "http" and not self.any_host:
            host = dict(scope.get("headers", ())).get(b"host", b"").decode("latin-1")
            if host_name(host) not in self.allowed:
                return await send_error(send, 400, "invalid_host", f"Host header {host!r} does not name this "
                                        "server (serve --allowed-host adds names)", "Host")
        await self.app(scope, receive, send)


async def send_error(send: Any, status: int, code: str, message: str, field: str | None = None,
                     headers: list[tuple[bytes, bytes]] | None = None) -> None:
    """Answer with the API's JSON error body from ASGI middleware."""
    body = json.dumps(error_dict(code, message, field)).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            *(headers or [])]})
    await send({"type": "http.response.body", "body": body})
