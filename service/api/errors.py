"""The API's error (an HTTP status and the JSON body ``{"code", "message", "field", "line"}``) and
the exception handlers that turn every failure into that body: a user's mistake is a 4xx naming
the field, never a 500."""
from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from pydantic_core import ErrorDetails
from starlette.exceptions import HTTPException as StarletteHTTPException

from dynamics.errors import StiffplanError
from service.errors import error_body, error_dict, http_status

log = logging.getLogger("stiffplan.service")


class ApiError(Exception):
    """An answer other than success: ``status`` and the error body's fields."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None, line: int | None = None,
                 headers: dict[str, str] | None = None):
        super().__init__(message)
        self.status, self.code, self.message, self.field, self.line = status, code, message, field, line
        self.headers = headers


def request_id(request: Request) -> str:
    """The id service.api.middleware.RequestId gave this request."""
    return str(getattr(request.state, "request_id", "-"))


def not_found(what: str, field: str = "id") -> ApiError:
    return ApiError(404, "not_found", f"no {what}", field)


def idempotency_conflict() -> ApiError:
    return ApiError(409, "idempotency_conflict", "this Idempotency-Key was used with a different request",
                    "Idempotency-Key")


def stiffplan_error(e: StiffplanError) -> ApiError:
    """A library error as the API's error (status and body from service.errors)."""
    b = error_body(e)
    return ApiError(http_status(e), b["code"], b["message"], b["field"], b["line"])


_TAGS = frozenset({"waypoint path", "segment path", "line", "arc"})  # union tags pydantic puts in a location


def where(loc: tuple | list) -> str:
    """A pydantic error location as the API names fields: ``paths[1].waypoints[0].x``."""
    out = ""
    for x in loc:
        if x == "body" and not out or x in _TAGS:
            continue
        out += f"[{x}]" if isinstance(x, int) else (f".{x}" if out else str(x))
    return out


def _loc(e: ErrorDetails | dict) -> str | None:
    return where(e.get("loc", ())) or None


def validation_error(err: ValidationError, prefix: str) -> ApiError:
    """A pydantic error of a part of the request (``prefix``: where it sits) as a 422 naming the
    first field, with up to five messages and the values that were refused."""
    errs = err.errors()

    def name(e: ErrorDetails) -> str:
        loc = where(e.get("loc", ()))
        return (f"{prefix}.{loc}" if prefix else loc) if loc else prefix or "body"

    field = name(errs[0])

    def one(e: ErrorDetails) -> str:
        got = f" (got {e['input']!r})" if "input" in e and not isinstance(e["input"], (dict, list)) else ""
        return f"{name(e)}: {e['msg']}{got}"

    return ApiError(422, "invalid_input", "; ".join(one(e) for e in errs[:5]), field)


def install_handlers(app: FastAPI) -> None:
    """Register the handlers: ApiError, request validation (422), HTTP errors (404, 405) and the
    last resort for a bug (500, logged)."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        return JSONResponse(error_dict(exc.code, exc.message, exc.field, exc.line), status_code=exc.status,
                            headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _req_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        errs = exc.errors()
        msg = "; ".join(f"{_loc(e) or 'body'}: {e.get('msg')}" for e in errs[:5])
        return JSONResponse(error_dict("invalid_input", msg, _loc(errs[0]) if errs else None), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        headers = dict(getattr(exc, "headers", None) or {})
        message = str(exc.detail)
        if exc.status_code == 405:  # Allow: every method of the path (the router names only the first route's)
            methods = sorted({m for rx, ms in app.state.methods_by_path if rx.match(request.url.path) for m in ms})
            headers["Allow"] = ", ".join(methods)
            message = f"{request.method} is not allowed here (allowed: {', '.join(methods)})"
        return JSONResponse(error_dict(code, message), status_code=exc.status_code, headers=headers or None)

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        # a bug or an unreachable database: logged with the request id; the answer tells no
        # exception text, SQL or parameters
        rid = request_id(request)
        log.error("internal error, request %s, %s %s", rid, request.method, request.url.path, exc_info=exc)
        return JSONResponse(error_dict("internal_error", f"internal error (request id {rid}; the server log has "
                                       "the details)"), status_code=500, headers={"X-Request-ID": rid})
