"""ASGI middleware of the API: the request id, the Host, Origin and Content-Type guard (the body: service.api.body)."""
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


UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
BODY_TYPES = ("application/json", "multipart/form-data")  # what a state-changing request may carry


def host_name(host: str) -> str:
    """The name in a Host header or an origin's authority, without the port and brackets, lower case."""
    h = host.strip().lower()
    if h.startswith("["):
        return h[1:h.find("]")] if "]" in h else h[1:]
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


class RequestGuard:
    """Refuse what a browser on another site, or a DNS-rebinding page, could send:

    - a Host header not naming this server (``allowed``: names, ``*`` for any): 400 ``invalid_host``;
    - a state-changing request (POST, PUT, PATCH, DELETE) whose ``Origin`` is neither this server's
      (the same host and port as the Host header) nor one of ``origins``: 403 ``forbidden_origin``
      (a request without Origin, as command-line clients send, passes);
    - a POST/PUT/PATCH whose Content-Type is not JSON or multipart: 415 ``unsupported_media_type``
      (the types an HTML form or a ``no-cors`` fetch can send without a preflight are refused).
    """

    def __init__(self, app: Any, allowed: tuple[str, ...], origins: tuple[str, ...] = ()):
        self.app = app
        self.any_host = "*" in allowed
        self.allowed = frozenset(host_name(h) for h in allowed)
        self.origins = frozenset(o.rstrip("/").lower() for o in origins)

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope.get("headers", ())}
        host = headers.get("host", "")
        if not self.any_host and host_name(host) not in self.allowed:
            return await send_error(send, 400, "invalid_host", f"Host header {host!r} does not name this server "
                                    "(serve --allowed-host adds names)", "Host")
        method = scope.get("method", "GET")
        if method in UNSAFE_METHODS:
            origin = headers.get("origin")
            if origin is not None and not self._origin_ok(origin, host):
                return await send_error(send, 403, "forbidden_origin", f"requests from origin {origin!r} are not "
                                        "accepted (only this server's own; serve --cors-origin adds one)", "Origin")
            ctype = headers.get("content-type", "").split(";", 1)[0].strip().lower()
            if method != "DELETE" and ctype not in BODY_TYPES:
                return await send_error(send, 415, "unsupported_media_type", f"Content-Type {ctype or 'missing'}: "
                                        "a request body must be application/json or multipart/form-data",
                                        "Content-Type")
        await self.app(scope, receive, send)

    def _origin_ok(self, origin: str, host: str) -> bool:
        o = origin.rstrip("/").lower()
        if o in self.origins:
            return True
        authority = o.split("://", 1)[1] if "://" in o else None
        return authority is not None and authority == host.strip().lower()


async def send_error(send: Any, status: int, code: str, message: str, field: str | None = None,
                     headers: list[tuple[bytes, bytes]] | None = None) -> None:
    """Answer with the API's JSON error body from ASGI middleware."""
    body = json.dumps(error_dict(code, message, field)).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            *(headers or [])]})
    await send({"type": "http.response.body", "body": body})
