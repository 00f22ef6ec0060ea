"""``stiffplan serve`` and ``stiffplan submit``: the planning service and its command-line client.

Wired into the CLI by ``register(app)``.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import typer

from service.config import default_db_path  # not service.store: sqlalchemy is imported only to serve


def _serve(host: str, port: int, db: str | None, workers: int, dask_scheduler: str | None,
           api_key_file: Path | None, cors: list[str], max_body: int, insecure: bool, log_level: str,
           extra_hosts: list[str], body_timeout: float) -> None:
    import uvicorn
    from service.api import create_app
    from service.config import Limits, ServiceConfig, allowed_hosts, is_loopback, load_keys, sqlite_url
    from rich.console import Console
    from rich.markup import escape
    err = Console(stderr=True)
    try:
        keys = load_keys(api_key_file)
    except (OSError, ValueError) as e:
        err.print(f"[bold red]error:[/] API keys: {escape(str(e))}")
        raise typer.Exit(2) from None
    if not keys.hashes and not is_loopback(host) and not insecure:
        err.print(f"[bold red]error:[/] --host {escape(repr(host))} is not a loopback address (the empty host and "
                  "the wildcards 0.0.0.0, :: listen on every interface) and no API key is configured; "
                  "set STIFFPLAN_API_KEYS or --api-key-file (or --insecure-no-auth)")
        raise typer.Exit(2)
    if not body_timeout > 0:
        err.print(f"[bold red]error:[/] --body-timeout: {body_timeout} must be > 0 seconds")
        raise typer.Exit(2)
    if workers < 1:
        err.print(f"[bold red]error:[/] --workers: {workers} must be >= 1")
        raise typer.Exit(2)
    _build_before_serving(err)
    url = db or sqlite_url(default_db_path())
    cfg = ServiceConfig(db_url=url, workers=workers, dask_scheduler=dask_scheduler, api_key_hashes=keys.hashes,
                        admin_key_hashes=keys.admin, cors_origins=tuple(cors), limits=Limits(max_body_bytes=max_body),
                        allowed_hosts=allowed_hosts(host, extra_hosts), body_timeout_s=body_timeout)
    app = create_app(cfg)
    from dynamics import interrupt
    with interrupt.suspended():  # uvicorn handles SIGINT/SIGTERM itself (graceful shutdown)
        uvicorn.run(app, host=host, port=port, log_level=log_level, timeout_graceful_shutdown=5)


def _build_before_serving(err) -> None:
    """Compile the built-in IWR's model functions the cache lacks (service.cache_build, as ``stiffplan
    cache build``) before the server listens, so that /readyz reports ready only once its workers
    load compiled libraries; nothing when the cache is off. The first start takes 1-3 minutes of gcc
    for the IWR's NLP. A cache directory that is not safe stops the server (exit 2); a failed
    compilation is printed and the server runs on the virtual machine."""
    from dynamics.cache_dir import default_directory
    from dynamics.errors import InputError
    from dynamics.function_source import BuildError
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.text import Text
    from service.cache_build import build_functions
    from service.usecases import resolve_robot
    if default_directory() is None:
        return
    try:
        with Progress(TextColumn("compiling {task.description} before serving"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), console=err, transient=True) as bar:
            task = bar.add_task("model functions", total=None)
            result = build_functions(resolve_robot("iwr"), progress=lambda done, total, name: bar.update(
                task, total=total, completed=done, description=name))
        err.print(result.message, markup=False, highlight=False)
    except InputError as e:
        err.print("[bold red]error:[/]", Text(str(e)))
        raise typer.Exit(2) from None
    except BuildError as e:
        err.print("[bold yellow]warning:[/] not compiled, serving on CasADi's virtual machine:", Text(str(e)))


def register(app: typer.Typer) -> None:
    """Add ``serve`` and ``submit`` to the stiffplan CLI."""

    @app.command()
    def serve(
        host: str = typer.Option("127.0.0.1", "--host", help="Address to bind; anything but loopback needs API keys."),
        port: int = typer.Option(8000, "--port", help="TCP port."),
        db: str | None = typer.Option(None, "--db", help=f"Database URL (postgresql://user@host/db or "
                                         f"sqlite:///file); default: the SQLite file ./{default_db_path()} "
                                         "(results are stored inside it)."),
        workers: int = typer.Option(2, "--workers", help="Worker processes (each keeps warm planners)."),
        dask_scheduler: str | None = typer.Option(None, "--dask-scheduler", help="Run jobs on this Dask "
                                                     "distributed scheduler (tcp://host:8786) instead."),
        api_key_file: Path | None = typer.Option(None, "--api-key-file", help="API keys, one a line "
                                                    "(plaintext or sha256:<hex>; 'admin ' before a key that sees "
                                                    "every job); also $STIFFPLAN_API_KEYS, $STIFFPLAN_ADMIN_KEYS "
                                                    "(comma-separated) and $STIFFPLAN_API_KEY_FILE."),
        cors: list[str] = typer.Option([], "--cors-origin", help="Allow this browser origin (CORS is off "
                                       "unless given; repeatable)."),
        max_body: int = typer.Option(5_000_000, "--max-body", help="Largest request body in bytes."),
        body_timeout: float = typer.Option(30.0, "--body-timeout", help="Seconds a request's body may take to "
                                           "arrive (then 408 and the connection is closed)."),
        insecure: bool = typer.Option(False, "--insecure-no-auth", help="Allow a non-loopback bind without keys."),
        extra_hosts: list[str] = typer.Option([], "--allowed-host", help="A name clients reach the server by "
                                              "(the Host header; loopback names and the bound address are "
                                              "allowed already; '*' allows any; repeatable)."),
        log_level: str = typer.Option("info", "--log-level", help="uvicorn log level."),
    ):
        """Run the planning service (HTTP API under /v1, web page at /)."""
        _serve(host, port, db, workers, dask_scheduler, api_key_file, cors, max_body, insecure, log_level,
               extra_hosts, body_timeout)

    @app.command()
    def submit(
        path_file: Path = typer.Argument(..., exists=True, dir_okay=False, readable=True,
                                         help="Path file (.csv, .json) to plan."),
        server: str = typer.Option(..., "--server", help="Service URL, e.g. http://127.0.0.1:8000"),
        robot: str = typer.Option("iwr", "--robot", help="Built-in robot name."),
        options: str | None = typer.Option(None, "--options", help="Plan options as JSON "
                                              "(e.g. '{\"spacing\": 1, \"seed\": 0}')."),
        wait: bool = typer.Option(False, "--wait", help="Wait for the job (progress bar) and download results."),
        out: Path | None = typer.Option(None, "--out", help="Directory for trajectory.csv, trajectory.json "
                                           "and plots/ (implies --wait)."),
        api_key: str | None = typer.Option(None, "--api-key", envvar="STIFFPLAN_API_KEY",
                                              help="API key (or $STIFFPLAN_API_KEY)."),
        idempotency_key: str | None = typer.Option(None, "--idempotency-key",
                                                      help="Repeat-safe submission key."),
        timeout: float = typer.Option(3600.0, "--timeout", help="Seconds to wait at most."),
    ):
        """Submit a path file to a running service; with --wait/--out follow it and fetch the results."""
        code = submit_file(path_file, server, robot, options, wait or out is not None, out, api_key,
                           idempotency_key, timeout)
        raise typer.Exit(code)


def submit_file(path_file: Path, server: str, robot: str, options: str | None, wait: bool,
                out: Path | None, api_key: str | None, idempotency_key: str | None,
                timeout: float) -> int:
    """The work of ``stiffplan submit``; returns the exit status (0 ok, 1 job failed, 2 user error)."""
    import httpx
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    err = Console(stderr=True)
    headers = {}
    if api_key:
        headers["X-API-Key"] = api_key
    if idempotency_key:
        headers["Idempotency-Key"] = idempotency_key
    try:
        opts = json.loads(options) if options else {}
    except ValueError as e:
        err.print(f"[bold red]error:[/] --options: not JSON ({e})")
        return 2
    base = server.rstrip("/")
    with httpx.Client(base_url=base, timeout=60, headers=headers) as c:
        try:
            r = c.post("/v1/plans", files={"file": (path_file.name, path_file.read_bytes())},
                       data={"robot": robot, "options": json.dumps(opts)})
        except httpx.HTTPError as e:
            err.print(f"[bold red]error:[/] {base}: {e}")
            return 2
        if r.status_code != 202:
            b = _json(r)
            err.print(f"[bold red]error:[/] {r.status_code} {b.get('code')}: {b.get('message')}")
            return 2
        job_id = r.json()["id"]
        loc = r.headers.get("location", f"/v1/plans/{job_id}")
        if not wait:
            print(json.dumps({"id": job_id, "state": r.json()["state"], "url": base + loc}))
            return 0
        t_end = time.monotonic() + timeout
        st = {}
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f} %"),
                      TimeElapsedColumn(), console=err, transient=True) as bar:
            task = bar.add_task("queued", total=1.0)
            while time.monotonic() < t_end:
                try:
                    st = c.get(loc).json()
                except httpx.HTTPError:  # server restarting: keep polling
                    time.sleep(1.0)
                    continue
                bar.update(task, description=f"{st['state']}: {st.get('stage') or ''}", completed=st["progress"])
                if st["state"] in ("succeeded", "failed", "cancelled"):
                    break
                time.sleep(0.3)
        if st.get("state") != "succeeded":
            e = st.get("error") or {}
            err.print(f"[bold red]job {job_id} {st.get('state', 'timed out')}:[/] {e.get('message', '')}")
            return 1
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            _save(out / "trajectory.csv", c.get(f"{loc}/trajectory").content)
            _save(out / "trajectory.json", c.get(f"{loc}/metadata").content)
            names = c.get(f"{loc}/plots").json()["plots"]
            (out / "plots").mkdir(exist_ok=True)
            for n in names:
                _save(out / "plots" / f"{n}.png", c.get(f"{loc}/plots/{n}.png").content)
            _save(out / "report.html", c.get(f"{loc}/report").content)
            err.print(f"wrote {out}/trajectory.csv, trajectory.json, report.html and {len(names)} plots")
        print(json.dumps({"id": job_id, "state": "succeeded", "summary": st.get("summary")}))
        return 0


def _json(r) -> dict:
    try:
        return r.json()
    except ValueError:
        return {"code": r.status_code, "message": r.text[:200]}


def _save(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_bytes(data)
    os.replace(tmp, path)
