"""Settings of the planning service and its API keys (stored hashed)."""
from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
from dataclasses import dataclass, field
from pathlib import Path

ENV_KEYS = "STIFFPLAN_API_KEYS"  # comma-separated plaintext keys (hashed on load, never kept)
ENV_KEY_FILE = "STIFFPLAN_API_KEY_FILE"  # a file: one key per line, plaintext or "sha256:<hex>"


def hash_key(key: str) -> str:
    """SHA-256 hex of an API key (keys are high-entropy tokens, so no slow hash is needed)."""
    return hashlib.sha256(key.strip().encode()).hexdigest()


def load_key_hashes(file: Path | None = None, env: dict | None = None) -> frozenset[str]:
    """Hashes of the API keys from ``$STIFFPLAN_API_KEYS`` and a key file (``file`` or
    ``$STIFFPLAN_API_KEY_FILE``); '#' lines and blanks in the file are skipped."""
    env = os.environ if env is None else env
    out = {hash_key(k) for k in env.get(ENV_KEYS, "").split(",") if k.strip()}
    file = file or (Path(env[ENV_KEY_FILE]) if env.get(ENV_KEY_FILE) else None)
    if file is not None:
        for raw in Path(file).read_text().splitlines():
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            if line.startswith("sha256:"):
                h = line[7:].strip().lower()
                if len(h) != 64 or any(c not in "0123456789abcdef" for c in h):
                    raise ValueError(f"{file}: 'sha256:' must be followed by 64 hex digits")
                out.add(h)
            else:
                out.add(hash_key(line))
    return frozenset(out)


def key_ok(key: str | None, hashes: frozenset[str]) -> bool:
    if not key:
        return False
    h = hash_key(key)
    return any(hmac.compare_digest(h, x) for x in hashes)


def is_loopback(host: str) -> bool:
    if host in ("localhost", ""):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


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
    api_key_hashes: frozenset = frozenset()
    cors_origins: tuple[str, ...] = ()
    limits: Limits = Limits()
    warm: bool = True

    @property
    def auth(self) -> bool:
        return bool(self.api_key_hashes)
