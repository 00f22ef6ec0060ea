"""The dependencies of the API's routes (FastAPI ``Depends``): the settings, the job store, the
executor and the caller's key. The application keeps the settings, store and executor in
``app.state`` (set up by the lifespan in service.api.app); a route names what it needs by
these annotated types, and a test may override any of them (``app.dependency_overrides``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Protocol

from fastapi import Depends, Header, Request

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


def presented_key(x_api_key: str | None, authorization: str | None) -> str | None:
    """The key of a request: ``X-API-Key`` or ``Authorization: Bearer <key>``."""
    if x_api_key is not None:
        return x_api_key
    if authorization and authorization.lower().startswith("bearer "):
        return authorization[7:].strip()
    return None


def require_key(settings: Settings, x_api_key: str | None = Header(None, description="API key"),
                authorization: str | None = Header(None, description="Bearer <API key>")) -> Caller:
    """The caller, when the server has no keys or the request carries a valid one; else 401."""
    if not settings.auth:
        return Caller("", admin=True)
    key = presented_key(x_api_key, authorization)
    if key is None or not key_ok(key, settings.api_key_hashes):
        raise ApiError(401, "unauthorized", "a valid API key is required (header X-API-Key or "
                       "Authorization: Bearer <key>)", headers={"WWW-Authenticate": "Bearer"})
    h = hash_key(key)
    return Caller(h, admin=h in settings.admin_key_hashes)


Authorized = Annotated[Caller, Depends(require_key)]
