"""Job store of the planning service (SQLAlchemy 2; SQLite by default, PostgreSQL by URL).

Tables (schema created and upgraded by Alembic, ``service/migrations``):
- ``jobs``: one row per job (plan, stiffness map, simulation): kind, state, progress and stage,
  timestamps, the stored input (JSON), the owner (the SHA-256 of the API key that submitted it, ""
  without keys), the idempotency scope (SHA-256 of owner and Idempotency-Key) and a hash of its request, the number
  of attempts (restart recovery), the cancel flag, the summary or the error (JSON).
- ``artefacts``: the large results of a job (trajectory CSV, metadata JSON, plot PNGs, the HTML
  report), stored IN the database as binary rows (so a result is written in the same
  transaction as its job's ``succeeded`` state: after a kill -9 a job is either finished with
  all its artefacts or not finished at all).
- ``batches``: a group of plan jobs submitted together (its owner and idempotency scope as a job's).

States (service.jobs): queued -> running -> succeeded | failed | cancelled; queued -> cancelled.
A row is read as the one job model, :class:`service.jobs.Job`, which the API answers with.
Leases (replicas: several servers on one database): a server claims a job under its id
(``claimed_by``) with a lease of :data:`LEASE_S` that its supervisor renews (:meth:`JobStore.heartbeat`)
while it runs the job; every write of a running job's progress and outcome is conditional on that
claim. A job whose lease has expired ran in a server that died: :meth:`JobStore.expire_leases`
(every server, every few seconds) queues it again once, and marks it failed (with the reason) when
it was already retried. So a job is re-queued only when its lease has expired.
ASSUMPTION: the replicas' clocks agree to well within the lease (NTP); the times are the servers'.
"""
from __future__ import annotations

import hashlib
import json
import uuid
from datetime import datetime, timedelta, UTC
from pathlib import Path
from typing import Any, TypeVar, cast
from collections.abc import Callable, Iterable

from sqlalchemy import (Boolean, DateTime, Float, ForeignKey, Integer, LargeBinary, String, Text, create_engine,
                        event, func, or_, select, update)
from sqlalchemy.engine import Engine
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker

from service.config import default_db_path, sqlite_url  # noqa: F401 (the store's URL helpers, re-exported)
from service.errors import error_dict
from service.jobs import FINAL_STATES, STATES, Job, Kind, RenderState, State  # noqa: F401 (the job model, re-exported)

R = TypeVar("R")
MAX_ATTEMPTS = 2  # a job whose server died twice while running it is failed, not retried again
LEASE_S = 10.0  # [s] a claim's lease; the supervisor renews it every HEARTBEAT_S (service.executors.supervisor)


def normalise_url(url: str) -> str:
    """``postgresql://`` -> the psycopg 3 driver; anything else unchanged."""
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    return url


def now() -> datetime:
    return datetime.now(UTC)


def iso(t: datetime | None) -> str | None:
    if t is None:
        return None
    if t.tzinfo is None:  # SQLite drops the zone; every time stored is UTC
        t = t.replace(tzinfo=UTC)
    return t.isoformat().replace("+00:00", "Z")


class Base(DeclarativeBase):
    pass


class BatchRow(Base):
    __tablename__ = "batches"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    idempotency_key: Mapped[str | None] = mapped_column(String(200), unique=True, nullable=True)
    request_hash: Mapped[str | None] = mapped_column(String(64), nullable=True)
    owner: Mapped[str] = mapped_column(String(64), default="", server_default="")


class JobRow(Base):
    __tablename__ = "jobs"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    state: Mapped[str] = mapped_column(String(16), index=True)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    stage: Mapped[str | None] = mapped_column(String(64), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    input_json: Mapped[str] = mapped_column(Text)
    idempotency_key: Mapped[str | None] = mapped_column(String(200), unique=True, nullable=True)
    request_hash: Mapped[str | None] = mapped_column(String(64), nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    summary_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    error_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    batch_id: Mapped[str | None] = mapped_column(String(32), ForeignKey("batches.id"), nullable=True, index=True)
    claimed_by: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)  # the running server
    lease_expires: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    render_state: Mapped[str | None] = mapped_column(String(16), nullable=True)
    owner: Mapped[str] = mapped_column(String(64), default="", server_default="", index=True)  # key hash


class ArtefactRow(Base):
    __tablename__ = "artefacts"
    job_id: Mapped[str] = mapped_column(String(32), ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    name: Mapped[str] = mapped_column(String(128), primary_key=True)
    media_type: Mapped[str] = mapped_column(String(64))
    data: Mapped[bytes] = mapped_column(LargeBinary)


def _snap(r: JobRow) -> Job:
    """The job model (service.jobs.Job) of a row."""
    return Job(id=r.id, kind=cast(Kind, r.kind), state=cast(State, r.state), progress=float(r.progress or 0.0),
               stage=r.stage,
               created_at=iso(r.created_at), started_at=iso(r.started_at), finished_at=iso(r.finished_at),
               updated_at=iso(r.updated_at), input=json.loads(r.input_json), attempts=int(r.attempts or 0),
               cancel_requested=bool(r.cancel_requested),
               summary=json.loads(r.summary_json) if r.summary_json else None,
               error=json.loads(r.error_json) if r.error_json else None, batch_id=r.batch_id, owner=r.owner or "",
               claimed_by=r.claimed_by, render_state=cast(RenderState | None, r.render_state))


def idempotency_scope(owner: str, key: str | None) -> str | None:
    """What the unique ``idempotency_key`` columns store: SHA-256 of the owner and the client's
    key, so that each API key has its own Idempotency-Keys (None without a key)."""
    if key is None:
        return None
    return hashlib.sha256(f"{owner}\n{key}".encode()).hexdigest()


def request_hash(payload: Any) -> str:
    """SHA-256 of the canonical JSON of a request (an idempotency key must not change meaning)."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


class IdempotencyConflict(Exception):
    """The Idempotency-Key was used before with a different request."""


def make_engine(url: str) -> Engine:
    url = normalise_url(url)
    if url.startswith("sqlite"):
        eng = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

        @event.listens_for(eng, "connect")
        def _pragmas(dbapi_conn, _):
            # WAL: readers never block the writer. synchronous=NORMAL: a commit is in the WAL file
            # when it returns, so a killed process (kill -9) loses nothing; only a power loss may
            # lose the last commits (FULL would fsync every commit, ~5 ms each).
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()
        return eng
    return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20)


def migrate(url: str) -> None:
    """Bring the database at ``url`` to the newest schema (Alembic ``upgrade head``)."""
    from alembic import command
    from alembic.config import Config
    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).with_name("migrations")))
    cfg.set_main_option("sqlalchemy.url", normalise_url(url).replace("%", "%%"))
    command.upgrade(cfg, "head")


class JobStore:
    """All reads and writes of jobs, batches and artefacts (thread-safe: a session per call)."""

    def __init__(self, url: str, run_migrations: bool = True):
        self.url = normalise_url(url)
        if run_migrations:
            migrate(self.url)
        self.engine = make_engine(self.url)
        self._session = sessionmaker(self.engine, expire_on_commit=False)

    def close(self) -> None:
        self.engine.dispose()

    def ping(self) -> bool:
        with self.engine.connect() as c:
            c.exec_driver_sql("SELECT 1")
        return True

    # ------------------------------------------------------------------ creation
    def create(self, kind: str, payload: dict, idempotency_key: str | None = None, owner: str = ""
               ) -> tuple[Job, bool]:
        """Insert a queued job of ``owner`` (the hash of its API key; "" without keys); with an
        idempotency key this owner used before, return (that job, False) (IdempotencyConflict for
        another request). Concurrent submissions with one key make one job."""
        h = request_hash({"kind": kind, **payload})

        def insert(s: Session) -> Job:
            row = self._job_row(kind, payload, h, idempotency_scope(owner, idempotency_key), owner, None)
            s.add(row)
            s.flush()
            return _snap(row)

        return self._once(JobRow, owner, idempotency_key, h, insert, _snap)

    def create_batch(self, items: list[tuple[str, dict]], idempotency_key: str | None = None, owner: str = ""
                     ) -> tuple[str, list[Job], bool]:
        """A batch of jobs [(kind, payload)] of ``owner`` in one transaction; returns (batch id,
        jobs, created); idempotency as :meth:`create`."""
        h = request_hash([[k, p] for k, p in items])

        def insert(s: Session) -> tuple[str, list[Job] | None]:
            b = BatchRow(id=uuid.uuid4().hex, created_at=now(), request_hash=h, owner=owner,
                         idempotency_key=idempotency_scope(owner, idempotency_key))
            s.add(b)
            s.flush()
            rows = [self._job_row(k, p, request_hash({"kind": k, **p}), None, owner, b.id) for k, p in items]
            s.add_all(rows)
            s.flush()
            return b.id, [_snap(r) for r in rows]

        def replay(old: BatchRow) -> tuple[str, list[Job] | None]:
            return old.id, None  # its jobs are read once this session has given its connection back

        (bid, jobs), created = self._once(BatchRow, owner, idempotency_key, h, insert, replay)
        return bid, (self.batch_jobs(bid) if jobs is None else jobs), created

    @staticmethod
    def _job_row(kind: str, payload: dict, h: str, scope: str | None, owner: str, batch_id: str | None) -> JobRow:
        t = now()
        return JobRow(id=uuid.uuid4().hex, kind=kind, state="queued", progress=0.0, stage="queued", created_at=t,
                      updated_at=t, input_json=json.dumps(payload), attempts=0, idempotency_key=scope,
                      request_hash=h, cancel_requested=False, batch_id=batch_id, owner=owner)

    def _once(self, table: Any, owner: str, key: str | None, h: str,
              insert: Callable[[Session], R], replay: Callable[[Any], R]) -> tuple[R, bool]:
        """Run ``insert`` in a transaction unless the owner's idempotency key is stored already
        (then ``replay`` of that row; it must not open another session: 20 concurrent replays
        holding two connections each exhaust the pool). A concurrent insert of the same key makes
        the database refuse the second (unique scope column): the loser reads the winner's row."""
        scope = idempotency_scope(owner, key)
        for attempt in range(2):
            with self._session() as s:
                if scope is not None:
                    old = s.scalar(select(table).where(table.idempotency_key == scope))
                    if old is not None:
                        if old.request_hash != h:
                            raise IdempotencyConflict(key)
                        return replay(old), False
                try:
                    out = insert(s)
                    s.commit()
                    return out, True
                except IntegrityError:
                    s.rollback()
                    if scope is None or attempt:
                        raise
        raise AssertionError("unreachable")  # pragma: no cover

    # ------------------------------------------------------------------ reads
    def get(self, job_id: str) -> Job | None:
        with self._session() as s:
            r = s.get(JobRow, job_id)
            return _snap(r) if r is not None else None

    def list_jobs(self, limit: int = 100, kind: str | None = None, owner: str | None = None) -> list[Job]:
        """The newest jobs (of ``kind``; of ``owner`` unless None), newest first."""
        with self._session() as s:
            q = select(JobRow).order_by(JobRow.created_at.desc()).limit(limit)
            if kind is not None:
                q = q.where(JobRow.kind == kind)
            if owner is not None:
                q = q.where(JobRow.owner == owner)
            return [_snap(r) for r in s.scalars(q)]

    def batch_owner(self, batch_id: str) -> str | None:
        """The owner of a batch (None: no such batch)."""
        with self._session() as s:
            b = s.get(BatchRow, batch_id)
            return b.owner if b is not None else None

    def batch_jobs(self, batch_id: str) -> list[Job]:
        with self._session() as s:
            q = select(JobRow).where(JobRow.batch_id == batch_id).order_by(JobRow.created_at, JobRow.id)
            return [_snap(r) for r in s.scalars(q)]

    def queued(self, limit: int = 50) -> list[Job]:
        with self._session() as s:
            q = (select(JobRow).where(JobRow.state == "queued").order_by(JobRow.created_at, JobRow.id)
                 .limit(limit))
            return [_snap(r) for r in s.scalars(q)]

    def count(self, state: str | None = None) -> int:
        with self._session() as s:
            q = select(func.count()).select_from(JobRow)
            if state is not None:
                q = q.where(JobRow.state == state)
            return int(s.scalar(q))

    def artefact(self, job_id: str, name: str) -> tuple[str, bytes] | None:
        with self._session() as s:
            r = s.get(ArtefactRow, (job_id, name))
            return (r.media_type, r.data) if r is not None else None

    def artefact_names(self, job_id: str) -> list[str]:
        with self._session() as s:
            return list(s.scalars(select(ArtefactRow.name).where(ArtefactRow.job_id == job_id)
                                  .order_by(ArtefactRow.name)))

    # ------------------------------------------------------------------ transitions
    def claim(self, job_id: str, claimed_by: str = "", lease_s: float = LEASE_S) -> Job | None:
        """queued -> running for ``claimed_by`` with a lease of ``lease_s`` (atomically; None when another
        claimer won or it was cancelled)."""
        t = now()
        with self._session() as s:
            n = s.execute(update(JobRow).where(JobRow.id == job_id, JobRow.state == "queued")
                          .values(state="running", started_at=t, updated_at=t, stage="starting", progress=0.0,
                                  attempts=JobRow.attempts + 1, claimed_by=claimed_by,
                                  lease_expires=t + timedelta(seconds=lease_s))).rowcount
            s.commit()
            return _snap(s.get(JobRow, job_id)) if n == 1 else None

    def heartbeat(self, claimed_by: str, job_ids: Iterable[str], lease_s: float = LEASE_S) -> set[str]:
        """Renew ``claimed_by``'s leases of its running jobs (and pending renders) ``job_ids``; the ids it
        still holds (a job missing from the answer was finished, cancelled or taken over after its
        lease expired)."""
        ids = list(job_ids)
        if not ids:
            return set()
        mine = (JobRow.id.in_(ids), JobRow.claimed_by == claimed_by,
                or_(JobRow.state == "running", JobRow.render_state == "pending"))
        with self._session() as s:
            s.execute(update(JobRow).where(*mine).values(lease_expires=now() + timedelta(seconds=lease_s)))
            s.commit()
            return set(s.scalars(select(JobRow.id).where(*mine)))

    @staticmethod
    def _running(job_id: str, claimed_by: str | None) -> tuple:
        """The condition of a write to a running job (by its claimed_by, when one is given)."""
        cond = (JobRow.id == job_id, JobRow.state == "running")
        return cond + ((JobRow.claimed_by == claimed_by,) if claimed_by is not None else ())

    def set_progress(self, job_id: str, stage: str, fraction: float, claimed_by: str | None = None) -> None:
        with self._session() as s:
            s.execute(update(JobRow).where(*self._running(job_id, claimed_by))
                      .values(stage=stage[:64], progress=min(max(float(fraction), 0.0), 1.0), updated_at=now()))
            s.commit()

    def succeed(self, job_id: str, summary: dict, artefacts: Iterable[tuple[str, str, bytes]],
                claimed_by: str | None = None, render_pending: bool = False, lease_s: float = LEASE_S) -> bool:
        """running -> succeeded with its summary and artefacts [(name, media type, data)], in one
        transaction; False (nothing written) when the job is no longer running (cancelled) or,
        with ``claimed_by``, no longer that claimed_by's. ``render_pending``: the plots and report come
        later (:meth:`rendered`); the claimed_by keeps a lease on that render."""
        t = now()
        return self._update_with_artefacts(
            job_id, self._running(job_id, claimed_by), artefacts, state="succeeded", progress=1.0, stage="done",
            finished_at=t, updated_at=t, summary_json=json.dumps(summary),
            render_state="pending" if render_pending else None,
            lease_expires=t + timedelta(seconds=lease_s) if render_pending else None)

    def _update_with_artefacts(self, job_id: str, cond: tuple, artefacts: Iterable[tuple[str, str, bytes]],
                               **values: Any) -> bool:
        """One transaction: the job row updated with ``values`` where ``cond`` holds, and the
        artefacts stored; nothing written (False) when the condition does not hold."""
        with self._session() as s:
            if s.execute(update(JobRow).where(*cond).values(**values)).rowcount != 1:
                s.rollback()
                return False
            for name, media, data in artefacts:
                s.merge(ArtefactRow(job_id=job_id, name=name, media_type=media, data=data))
            s.commit()
            return True

    def claim_renders(self, claimed_by: str, lease_s: float = LEASE_S, limit: int = 10) -> list[Job]:
        """Succeeded plan jobs whose render is pending under an expired lease (the server that
        planned them died before rendering): taken over by ``claimed_by`` with a new lease."""
        t = now()
        out = []
        with self._session() as s:
            q = (select(JobRow).where(JobRow.render_state == "pending", JobRow.state == "succeeded",
                                      or_(JobRow.lease_expires.is_(None), JobRow.lease_expires < t))
                 .limit(limit).with_for_update(skip_locked=True))
            for r in s.scalars(q):
                r.claimed_by, r.lease_expires = claimed_by, t + timedelta(seconds=lease_s)
                out.append(r)
            s.commit()
            return [_snap(r) for r in out]

    def rendered(self, job_id: str, artefacts: Iterable[tuple[str, str, bytes]], claimed_by: str | None = None,
                 ok: bool = True) -> bool:
        """A pending render done (its artefacts stored with the state ``done``, in one transaction)
        or failed (``ok`` False: state ``failed``); False when it is not pending (for ``claimed_by``)."""
        cond = (JobRow.id == job_id, JobRow.render_state == "pending") + (
            (JobRow.claimed_by == claimed_by,) if claimed_by is not None else ())
        return self._update_with_artefacts(job_id, cond, artefacts, render_state="done" if ok else "failed",
                                           lease_expires=None, updated_at=now())

    def fail(self, job_id: str, error: dict, state: str = "failed", claimed_by: str | None = None) -> bool:
        """running|queued -> failed (or cancelled) with the error body (with ``claimed_by``: only while
        it is that claimed_by's running job)."""
        t = now()
        cond = self._running(job_id, claimed_by) if claimed_by is not None else (
            JobRow.id == job_id, JobRow.state.in_(("running", "queued")))
        with self._session() as s:
            n = s.execute(update(JobRow).where(*cond)
                          .values(state=state, finished_at=t, updated_at=t, error_json=json.dumps(error),
                                  stage=state, lease_expires=None)).rowcount
            s.commit()
            return n == 1

    def request_cancel(self, job_id: str) -> Job | None:
        """Queued: cancelled at once. Running: the cancel flag is set (the executor stops it)."""
        with self._session() as s:
            t = now()
            s.execute(update(JobRow).where(JobRow.id == job_id, JobRow.state == "queued")
                      .values(state="cancelled", stage="cancelled", finished_at=t, updated_at=t,
                              cancel_requested=True,
                              error_json=json.dumps(error_dict("cancelled", "cancelled before it started"))))
            s.execute(update(JobRow).where(JobRow.id == job_id, JobRow.state == "running")
                      .values(cancel_requested=True, updated_at=t))
            s.commit()
            r = s.get(JobRow, job_id)
            return _snap(r) if r is not None else None

    def cancel_requested(self, claimed_by: str | None = None) -> list[str]:
        """Ids of running jobs (of ``claimed_by``, when given) whose cancellation was asked for."""
        q = select(JobRow.id).where(JobRow.state == "running", JobRow.cancel_requested.is_(True))
        with self._session() as s:
            return list(s.scalars(q.where(JobRow.claimed_by == claimed_by) if claimed_by is not None else q))

    def retry(self, job_id: str, reason: str, claimed_by: str | None = None) -> str | None:
        """running -> queued again after the process running it died (its worker, or a replica's
        server), as :meth:`recover` does after a server death: failed with ``reason`` once it
        has had :data:`MAX_ATTEMPTS`, cancelled if its cancellation was asked for. Returns the new
        state (None: the job was no longer running)."""
        t = now()
        with self._session() as s:
            r = s.get(JobRow, job_id, with_for_update=True)
            if r is None or r.state != "running" or (claimed_by is not None and r.claimed_by != claimed_by):
                return None
            r.claimed_by, r.lease_expires = None, None
            if r.cancel_requested:
                r.state, r.stage, r.finished_at = "cancelled", "cancelled", t
                r.error_json = json.dumps(error_dict("cancelled", "cancelled by the client"))
            elif r.attempts >= MAX_ATTEMPTS:
                r.state, r.stage, r.finished_at = "failed", "failed", t
                r.error_json = json.dumps(error_dict(
                    "worker_died", f"{reason}; it stopped {r.attempts} times while running this job and "
                                   "is not retried again"))
            else:
                r.state, r.stage, r.progress, r.started_at = "queued", "queued (worker restarted)", 0.0, None
            r.updated_at = t
            state = r.state
            s.commit()
            return state

    def expire_leases(self) -> tuple[list[str], list[str]]:
        """Running jobs whose lease has expired (their server died) are queued again or failed, as
        :meth:`recover`; returns (requeued ids, failed ids)."""
        return self.recover(expired_before=now())

    def recover(self, expired_before: datetime | None = None) -> tuple[list[str], list[str]]:
        """Jobs left ``running`` by a dead server are queued again (first death) or failed (second
        death): all of them (one server on the database, at its start-up), or with
        ``expired_before`` those whose lease expired before then (or that have none). Rows are
        locked (PostgreSQL: FOR UPDATE SKIP LOCKED), so two servers never both take one over.
        Returns (requeued ids, failed ids)."""
        requeued, failed = [], []
        t = now()
        q = select(JobRow).where(JobRow.state == "running")
        if expired_before is not None:
            q = q.where(or_(JobRow.lease_expires.is_(None), JobRow.lease_expires < expired_before))
        with self._session() as s:
            for r in s.scalars(q.with_for_update(skip_locked=True)):
                r.claimed_by, r.lease_expires = None, None
                if r.cancel_requested:
                    r.state, r.stage, r.finished_at = "cancelled", "cancelled", t
                    r.error_json = json.dumps(error_dict("cancelled", "cancelled (the server stopped while the job "
                                                         "was being cancelled)"))
                    failed.append(r.id)
                elif r.attempts >= MAX_ATTEMPTS:
                    r.state, r.stage, r.finished_at = "failed", "failed", t
                    r.error_json = json.dumps(error_dict(
                        "server_died", f"the server stopped {r.attempts} times while running this job; "
                                       "it is not retried again"))
                    failed.append(r.id)
                else:
                    r.state, r.stage, r.progress, r.started_at = "queued", "queued (server restarted)", 0.0, None
                    requeued.append(r.id)
                r.updated_at = t
            s.commit()
        return requeued, failed
