"""Test support for the planning service: a real uvicorn server in a subprocess and a throwaway
PostgreSQL server (Debian's pg_ctl; run as the ``postgres`` user when the tests run as root)."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from glob import glob
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]

# a 20 mm line through point A at the thesis orientation, 2 mm/s (plans in about a second)
LINE20 = {"units": {"length": "mm", "angle": "deg", "feed": "mm/s"}, "waypoints": [
    {"x": 1490.0, "y": 1000.0, "z": 0.0, "roll": 150.0, "pitch": 0.0, "yaw": -150.0, "feed": 2.0},
    {"x": 1510.0, "y": 1000.0, "z": 0.0, "roll": 150.0, "pitch": 0.0, "yaw": -150.0, "feed": 2.0}]}


def line(length_mm: float, x0: float = 1500.0) -> dict:
    """A straight path along x starting at x0 (mm), the thesis orientation, 2 mm/s."""
    d = {"units": dict(LINE20["units"]), "waypoints": [dict(w) for w in LINE20["waypoints"]]}
    d["waypoints"][0]["x"], d["waypoints"][1]["x"] = x0 - length_mm / 2, x0 + length_mm / 2
    return d


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``stiffplan serve`` on 127.0.0.1 in a subprocess (its own process group)."""

    def __init__(self, db_url: str, workers: int = 2, env: dict | None = None, log: Path | None = None,
                 extra: list[str] | None = None):
        self.db_url, self.workers = db_url, workers
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", **(env or {})}
        self.log = log
        self.extra = extra or []
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 120.0) -> Server:
        out = open(self.log, "ab") if self.log else subprocess.DEVNULL
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1", "--port", str(self.port),
             "--db", self.db_url, "--workers", str(self.workers), "--log-level", "warning", *self.extra],
            cwd=str(ROOT), env=self.env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode} (log: {self.log})")
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"server not ready after {timeout} s (log: {self.log})")

    def kill9(self) -> None:
        """SIGKILL the server process only (its workers must die with it by themselves)."""
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)


def wait_final(client: httpx.Client, loc: str, timeout: float = 120.0, every: float = 0.1) -> dict:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        st = client.get(loc).json()
        if st["state"] in ("succeeded", "failed", "cancelled"):
            return st
        time.sleep(every)
    raise TimeoutError(f"{loc} not finished after {timeout} s: {st}")


def pg_bin() -> Path | None:
    found = sorted(glob("/usr/lib/postgresql/*/bin/pg_ctl"))
    if found:
        return Path(found[-1]).parent
    p = shutil.which("pg_ctl")
    return Path(p).parent if p else None


class PostgresServer:
    """initdb + pg_ctl start on a free port in a temporary directory; URL for SQLAlchemy."""

    def __init__(self):
        import tempfile
        self.bin = pg_bin()
        if self.bin is None:
            raise RuntimeError("PostgreSQL (pg_ctl) is not installed: apt-get install postgresql")
        # a fresh directory under /tmp (pytest's tmp dirs are private to root, which postgres cannot enter)
        self.base = Path(tempfile.mkdtemp(prefix="stiffplan-pg-"))
        self.data = self.base / "data"
        self.port = free_port()
        self.as_root = os.geteuid() == 0
        self.user = "postgres" if self.as_root else None

    def _run(self, *args: str) -> None:
        cmd = list(args)
        if self.as_root:
            cmd = ["runuser", "-u", "postgres", "--", *cmd]
        r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()}")

    def start(self) -> PostgresServer:
        if self.as_root:
            shutil.chown(self.base, "postgres", "postgres")
            os.chmod(self.base, 0o700)
        self._run(str(self.bin / "initdb"), "-D", str(self.data), "-A", "trust", "-U", "stiffplan", "--no-sync")
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-l", str(self.base / "log"), "-w", "-o",
                  f"-p {self.port} -k {self.base} -h 127.0.0.1 -F", "start")
        self._run(str(self.bin / "createdb"), "-h", "127.0.0.1", "-p", str(self.port), "-U", "stiffplan", "jobs")
        return self

    @property
    def url(self) -> str:
        return f"postgresql+psycopg://stiffplan@127.0.0.1:{self.port}/jobs"

    def stop(self) -> None:
        try:
            self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "stop")
        except RuntimeError:
            pass
        shutil.rmtree(self.base, ignore_errors=True)
