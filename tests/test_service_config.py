"""API keys and the bind rule of ``stiffplan serve`` (no server is started).

Facts: keys are kept as SHA-256 hashes only (from the environment or a file, where a line may
already be a hash); a key is accepted exactly when its hash is known; binding to a non-loopback
address without keys is refused with exit status 2 before anything listens.
"""
from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

from service.config import hash_key, is_loopback, key_ok, load_key_hashes
from tests.service_support import ROOT


def test_keys_hashed_from_env_and_file(tmp_path):
    f = tmp_path / "keys"
    f.write_text("# service keys\nplain-key-1\n\nsha256:" + hashlib.sha256(b"hashed-key-2").hexdigest() + "\n")
    hashes = load_key_hashes(f, env={"STIFFPLAN_API_KEYS": "env-key-3, env-key-4"})
    assert hashes == {hash_key(k) for k in ("plain-key-1", "hashed-key-2", "env-key-3", "env-key-4")}
    assert all(len(h) == 64 and "key" not in h for h in hashes)  # nothing in plaintext
    assert key_ok("hashed-key-2", hashes) and key_ok("env-key-4", hashes)
    assert not key_ok("plain-key-2", hashes) and not key_ok("", hashes) and not key_ok(None, hashes)


def test_loopback():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")


def test_serve_refuses_open_bind_without_keys(tmp_path):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--host", "0.0.0.0", "--port", "1",
                        "--db", f"sqlite:///{tmp_path}/x.db"], cwd=str(ROOT), env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "API key" in r.stderr
    assert not (tmp_path / "x.db").exists()  # refused before opening anything


def test_open_and_wildcard_hosts_are_not_loopback():
    for h in ("", " ", "0.0.0.0", "::", "[::]", "*", "::ffff:0.0.0.0", "example.com"):
        assert not is_loopback(h), h
    for h in ("127.0.0.1", "127.1.2.3", "::1", "[::1]", "localhost", "LOCALHOST"):
        assert is_loopback(h), h


def test_serve_refuses_the_empty_host_without_keys(tmp_path):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    for host in ("", "::"):
        r = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--host", host, "--port", "1",
                            "--db", f"sqlite:///{tmp_path}/x.db"], cwd=str(ROOT), env=env, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2 and "not a loopback address" in r.stderr, (host, r.stderr)
    assert not (tmp_path / "x.db").exists()


def test_empty_key_file_is_an_error(tmp_path):
    import pytest
    f = tmp_path / "keys"
    f.write_text("# no keys yet\n\n")
    with pytest.raises(ValueError, match="no API key"):
        load_key_hashes(f, env={})
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--api-key-file", str(f), "--port", "1",
                        "--db", f"sqlite:///{tmp_path}/x.db"], cwd=str(ROOT), env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "no API key" in r.stderr and not (tmp_path / "x.db").exists()


def test_admin_keys():
    from service.config import load_keys
    import tempfile
    with tempfile.NamedTemporaryFile("w", suffix=".keys") as f:
        f.write("user-1\nadmin boss-2\nadmin sha256:" + hashlib.sha256(b"boss-3").hexdigest() + "\n")
        f.flush()
        keys = load_keys(Path(f.name), env={"STIFFPLAN_ADMIN_KEYS": "boss-4"})
    assert keys.hashes == {hash_key(k) for k in ("user-1", "boss-2", "boss-3", "boss-4")}
    assert keys.admin == {hash_key(k) for k in ("boss-2", "boss-3", "boss-4")}
