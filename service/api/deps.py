"""The dependencies of the API's routes (FastAPI ``Depends``): the settings, the job store, the
executor and the caller's key. The application keeps the settings, store and executor in
``app.state`` (set up by the lifespan in service.api.app); a route names what it needs by
these annotated types, and a test may override any of them (``app.dependency_overrides``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Protocol

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from service.api.errors import ApiError
from service.config import ServiceConfig, hash_key, key_ok
from service.store import JobStore


class Executor(Protocol):
    """What the API asks of the executor (service.executors.Supervisor)."""

    backend: Any  # has describe() -> dict

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def wake(self) -> None: ...
    def ready(self) -> bool: ...


def get_settings(request: Request) -> ServiceConfig:
    return request.app.state.config


def get_store(request: Request) -> JobStore:
    return request.app.state.store


def get_executor(request: Request) -> Executor:
    return request.app.state.executor


Settings = Annotated[ServiceConfig, Depends(get_settings)]
Store = Annotated[JobStore, Depends(get_store)]
Exec = Annotated[Executor, Depends(get_executor)]


@dataclass(frozen=True)
class Caller:
    """Who sends the request: the SHA-256 of its API key ("" when the server has no keys) and
    whether it is an admin key (sees and cancels every job; every caller is, without keys)."""

    key_hash: str
    admin: bool

    def owns(self, owner: str) -> bool:
        """Whether this caller may see a job or batch of ``owner``."""
        return self.admin or owner == self.key_hash

    @property
    def scope(self) -> str | None:
        """The owner to list jobs of (None: all)."""
        return None if self.admin else self.key_hash


# the two ways to present a key, as OpenAPI security schemes (either one)
API_KEY_HEADER = APIKeyHeader(name="X-API-Key", auto_error=False, description="An API key of the server.")
BEARER = HTTPBearer(auto_error=False, description="Authorization: Bearer <API key>.")


def require_key(settings: Settings, x_api_key: str | None = Security(API_KEY_HEADER),
                bearer: HTTPAuthorizationCredentials | None = Security(BEARER)) -> Caller:
    """The caller, when the server has no keys or the request carries a valid one (``X-API-Key``
    or ``Authorization: Bearer <key>``); else 401."""
    if not settings.auth:
        return Caller("", admin=True)
    key = x_api_key if x_api_key is not None else (bearer.credentials if bearer is not None else None)
    if key is None or not key_ok(key, settings.api_key_hashes):
        raise ApiError(401, "unauthorized", "a valid API key is required (header X-API-Key or "
                       "Authorization: Bearer <key>)", headers={"WWW-Authenticate": "Bearer"})
    h = hash_key(key)
    return Caller(h, admin=h in settings.admin_key_hashes)


Authorized = Annotated[Caller, Depends(require_key)]


BODY_TYPES = ("application/json", "multipart/form-data")  # what a POST may carry


def same_site(request: Request, settings: Settings) -> None:
    """What a browser on another site could send without asking (a form post, a ``no-cors``
    fetch) is refused, after routing (an unknown method stays 405):

    - a POST or DELETE whose ``Origin`` is neither this server's (the Host header's host and
      port) nor one of ``settings.cors_origins``: 403 ``forbidden_origin``; a request without
      Origin, as command-line clients send, passes;
    - a POST whose Content-Type is not JSON or multipart: 415 ``unsupported_media_type``.
    """
    if request.method not in ("POST", "DELETE"):
        return
    origin = request.headers.get("origin")
    if origin is not None and not _origin_ok(origin, request.headers.get("host", ""), settings.cors_origins):
        raise ApiError(403, "forbidden_origin", f"requests from origin {origin!r} are not accepted (only this "
                       "server's own; serve --cors-origin adds one)", "Origin")
    ctype = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
    if request.method == "POST" and ctype not in BODY_TYPES:
        raise ApiError(415, "unsupported_media_type", f"Content-Type {ctype or 'missing'}: a request body must "
                       "be application/json or multipart/form-data", "Content-Type")


def _origin_ok(origin: str, host: str, allowed: tuple[str, ...]) -> bool:
    o = origin.rstrip("/").lower()
    if o in {a.rstrip("/").lower() for a in allowed}:
        return True
    return "://" in o and o.split("://", 1)[1] == host.strip().lower()
