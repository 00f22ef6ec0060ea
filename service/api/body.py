"""The request body, read and checked before any route sees it (ASGI middleware :class:`BodyGuard`).

- Size: a declared Content-Length over the limit, or a body that grows beyond it, is refused
  with 413.
- Time: the whole body must arrive within ``timeout_s`` of the request's start (a stalled or
  trickling body ties up a connection otherwise; uvicorn has no such timeout): 408, and the
  connection is closed.
- JSON (``application/json``): parsed off the event loop and checked as a whole: nesting at most
  :data:`MAX_DEPTH` levels, integers at most 2^53 in magnitude, numbers finite (no NaN,
  Infinity or overflowing exponents), every string and key valid Unicode (no lone surrogates
  from ``\\ud800`` escapes). A body failing a check is 422 naming the field
  (``path.waypoints[3].x``); the routes then parse a body that is known to be sound.

The body is then handed to the application from memory.
"""
from __future__ import annotations

import asyncio
import json
import math
import time
from typing import Any

from starlette.concurrency import run_in_threadpool

from service.api.middleware import send_error

MAX_DEPTH = 32  # a path document nests 4 levels, a robot description about 6
MAX_INT = 2 ** 53  # integers beyond are not exact as IEEE doubles (what every JSON client uses)
BODY_TIMEOUT_S = 30.0  # the default of `serve --body-timeout`


class BodyRejected(Exception):
    """A JSON body that parses but fails a check (or does not parse): message and field."""

    def __init__(self, message: str, field: str):
        super().__init__(message)
        self.message, self.field = message, field


class _LongInt(str):
    """An integer literal too long to be a number the API takes (kept as its text)."""


def _parse_int(text: str) -> int | _LongInt:
    return _LongInt(text) if len(text.lstrip("-")) > 16 else int(text)


def _where(path: tuple[str | int, ...]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out or "body"


def _bad_text(s: str) -> bool:
    if s.isascii():
        return False
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def check_value(doc: Any, prefix: tuple[str | int, ...] = ()) -> None:
    """Check a parsed JSON value (depth, numbers, Unicode); raise BodyRejected naming the field.
    Iterative: a deep document does not exhaust the stack."""
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(doc, prefix)]
    while stack:
        v, path = stack.pop()
        if len(path) - len(prefix) > MAX_DEPTH:
            raise BodyRejected(f"{_where(path[:len(prefix) + MAX_DEPTH])}: nested deeper than {MAX_DEPTH} levels",
                               _where(path[:len(prefix) + MAX_DEPTH]))
        if isinstance(v, dict):
            for k, x in v.items():
                if _bad_text(k):
                    raise BodyRejected(f"{_where(path)}: a key is not valid Unicode (a lone surrogate: "
                                       f"{k.encode('utf-8', 'backslashreplace').decode()!r})", _where(path))
                stack.append((x, (*path, k)))
        elif isinstance(v, list):
            stack.extend((x, (*path, i)) for i, x in enumerate(v))
        elif isinstance(v, _LongInt):
            raise BodyRejected(f"{_where(path)}: an integer of {len(v.lstrip('-'))} digits; numbers must be at "
                               "most 2^53 in magnitude", _where(path))
        elif isinstance(v, bool) or v is None:
            continue
        elif isinstance(v, int):
            if abs(v) > MAX_INT:
                raise BodyRejected(f"{_where(path)}: {v} is beyond 2^53 in magnitude", _where(path))
        elif isinstance(v, float):
            if not math.isfinite(v):
                raise BodyRejected(f"{_where(path)}: not a finite number (NaN, Infinity or an exponent beyond the "
                                   "range of a double)", _where(path))
        elif isinstance(v, str) and _bad_text(v):
            raise BodyRejected(f"{_where(path)}: not valid Unicode (a lone surrogate)", _where(path))


def parse_json(data: bytes | str, field: str = "body") -> Any:
    """Parse and check JSON text (``field``: where it sits in the request, for the messages)."""
    prefix: tuple[str | int, ...] = () if field == "body" else (field,)
    try:
        doc = json.loads(data, parse_int=_parse_int)
    except RecursionError:
        raise BodyRejected(f"{field}: nested deeper than {MAX_DEPTH} levels", field) from None
    except json.JSONDecodeError as e:
        raise BodyRejected(f"{field}: not JSON (line {e.lineno} column {e.colno}: {e.msg})", field) from None
    except (ValueError, UnicodeDecodeError):
        raise BodyRejected(f"{field}: not JSON (not UTF-8 text)", field) from None
    check_value(doc, prefix)
    return doc


class _TooSlow(Exception):
    pass


class BodyGuard:
    """ASGI middleware: read a request's body within ``limit`` bytes and ``timeout_s`` seconds,
    check a JSON body (:func:`parse_json`) and pass the body on from memory."""

    def __init__(self, app: Any, limit: int, timeout_s: float = BODY_TIMEOUT_S):
        self.app, self.limit, self.timeout_s = app, limit, timeout_s

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope.get("method") in ("GET", "HEAD", "OPTIONS"):
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers", ()))
        declared = headers.get(b"content-length")
        if declared is not None:
            try:
                n = int(declared)
            except ValueError:
                n = -1
            if n < 0:
                return await send_error(send, 400, "invalid_input", "invalid Content-Length", "Content-Length")
            if n > self.limit:
                return await self._too_large(send, n)
        body = bytearray()
        deadline = time.monotonic() + self.timeout_s
        more = True
        try:
            while more:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise _TooSlow
                msg = await asyncio.wait_for(receive(), left)
                if msg["type"] == "http.disconnect":
                    return
                body += msg.get("body", b"")
                more = msg.get("more_body", False)
                if len(body) > self.limit:
                    return await self._too_large(send, len(body))
        except (_TooSlow, TimeoutError):
            return await send_error(send, 408, "body_timeout", f"the request body did not arrive within "
                                    f"{self.timeout_s:g} s ({len(body)} bytes received)", "body",
                                    headers=[(b"connection", b"close")])
        ctype = headers.get(b"content-type", b"").split(b";", 1)[0].strip().lower()
        if ctype == b"application/json" and body:
            try:
                await run_in_threadpool(parse_json, bytes(body))
            except BodyRejected as e:
                return await send_error(send, 422, "invalid_input", e.message, e.field)
        sent = False

        async def replay() -> dict:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()  # after the body: the disconnect, whenever it comes

        await self.app(scope, replay, send)

    async def _too_large(self, send: Any, n: int) -> None:
        await send_error(send, 413, "too_large", f"request body of {n} bytes; at most {self.limit} are accepted",
                         headers=[(b"connection", b"close")])
