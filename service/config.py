"""Settings of the planning service and its API keys (stored hashed)."""
from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

ENV_KEYS = "STIFFPLAN_API_KEYS"  # comma-separated plaintext keys (hashed on load, never kept)
ENV_KEY_FILE = "STIFFPLAN_API_KEY_FILE"  # a file: one key per line, plaintext or "sha256:<hex>"


def hash_key(key: str) -> str:
    """SHA-256 hex of an API key (keys are high-entropy tokens, so no slow hash is needed)."""
    return hashlib.sha256(key.strip().encode()).hexdigest()


ENV_ADMIN_KEYS = "STIFFPLAN_ADMIN_KEYS"  # comma-separated admin keys: they see and cancel every job


@dataclass(frozen=True)
class ApiKeys:
    """The SHA-256 hashes of the accepted API keys (``hashes``, admin keys included) and of the
    admin keys among them (``admin``: they see and cancel every key's jobs)."""

    hashes: frozenset[str] = frozenset()
    admin: frozenset[str] = frozenset()


def _key_line(line: str, where: str) -> tuple[str, bool]:
    """(hash, admin) of one key line: ``[admin ]<key>`` or ``[admin ]sha256:<64 hex digits>``."""
    admin = line.startswith("admin ")
    if admin:
        line = line[6:].strip()
    if line.startswith("sha256:"):
        h = line[7:].strip().lower()
        if len(h) != 64 or any(c not in "0123456789abcdef" for c in h):
            raise ValueError(f"{where}: 'sha256:' must be followed by 64 hex digits")
        return h, admin
    return hash_key(line), admin


def load_keys(file: Path | None = None, env: Mapping[str, str] | None = None) -> ApiKeys:
    """The API keys from ``$STIFFPLAN_API_KEYS``, ``$STIFFPLAN_ADMIN_KEYS`` (comma-separated) and a
    key file (``file`` or ``$STIFFPLAN_API_KEY_FILE``: one key a line, ``admin `` before an admin
    key; '#' lines and blanks skipped). A key file without a key is an error (it would silently
    switch authentication off)."""
    env = os.environ if env is None else env
    plain = [k.strip() for k in env.get(ENV_KEYS, "").split(",") if k.strip()]
    admin_plain = [k.strip() for k in env.get(ENV_ADMIN_KEYS, "").split(",") if k.strip()]
    hashes = {hash_key(k) for k in plain + admin_plain}
    admin = {hash_key(k) for k in admin_plain}
    file = file or (Path(env[ENV_KEY_FILE]) if env.get(ENV_KEY_FILE) else None)
    if file is not None:
        found = 0
        for n, raw in enumerate(Path(file).read_text().splitlines(), start=1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            h, is_admin = _key_line(line, f"{file}:{n}")
            hashes.add(h)
            if is_admin:
                admin.add(h)
            found += 1
        if not found:
            raise ValueError(f"{file}: no API key in the file (an empty key file would switch authentication "
                             "off; remove the option to run without keys)")
    return ApiKeys(frozenset(hashes), frozenset(admin))


def load_key_hashes(file: Path | None = None, env: Mapping[str, str] | None = None) -> frozenset[str]:
    """Hashes of every accepted API key (load_keys)."""
    return load_keys(file, env).hashes


def key_ok(key: str | None, hashes: frozenset[str]) -> bool:
    if not key:
        return False
    h = hash_key(key)
    return any(hmac.compare_digest(h, x) for x in hashes)


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` listens on this machine only: ``localhost``, 127.0.0.0/8, ``::1``
    (also ``[::1]``). Anything else counts as open: the empty host, the wildcards ``0.0.0.0``,
    ``::``, ``[::]`` and ``*``, and every name or address of another interface."""
    h = host.strip()
    if h.startswith("[") and h.endswith("]"):
        h = h[1:-1]
    if h.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")


def allowed_hosts(bind: str, extra: Sequence[str] = ()) -> tuple[str, ...]:
    """The names a request's Host header may carry (port aside): the loopback names, the bound
    address unless it is a wildcard (then this machine's host names), and ``extra`` (``*``: any)."""
    h = bind.strip().strip("[]").lower()
    names = list(LOOPBACK_NAMES)
    if h in ("", "0.0.0.0", "::", "*"):
        import socket
        names += [socket.gethostname().lower(), socket.getfqdn().lower()]
    else:
        names.append(h)
    names += [e.strip().strip("[]").lower() for e in extra if e.strip()]
    return tuple(dict.fromkeys(names))


@dataclass(frozen=True)
class Limits:
    """Input limits (a request beyond them is refused with 413 / 422)."""

    max_body_bytes: int = 5_000_000  # whole request
    max_input_waypoints: int = 20_000  # waypoints in the path file as sent
    max_waypoints: int = 20_000  # waypoints after discretisation at the requested spacing
    max_path_length_m: float = 50.0  # tool path length
    max_batch: int = 100  # paths per batch
    max_map_points: int = 10_201  # grid points of a stiffness map (101 x 101)


def default_db_path() -> Path:
    """The embedded database used when no URL is given: ``./stiffplan-service.db`` (the working
    directory of ``stiffplan serve``); artefacts live inside it."""
    return Path("stiffplan-service.db")


def sqlite_url(path: Path) -> str:
    return f"sqlite:///{Path(path).resolve()}"


@dataclass(frozen=True)
class ServiceConfig:
    db_url: str = field(default_factory=lambda: sqlite_url(default_db_path()))
    workers: int = 2
    dask_scheduler: str | None = None
    api_key_hashes: frozenset[str] = frozenset()
    admin_key_hashes: frozenset[str] = frozenset()  # a subset of api_key_hashes: they see every job
    cors_origins: tuple[str, ...] = ()  # browser origins allowed besides the server's own (CORS, Origin check)
    allowed_hosts: tuple[str, ...] = LOOPBACK_NAMES  # Host header names (config.allowed_hosts); "*": any
    limits: Limits = Limits()
    warm: bool = True
    body_timeout_s: float = 30.0  # a request body must have arrived this long after the request started

    @property
    def auth(self) -> bool:
        return bool(self.api_key_hashes)
