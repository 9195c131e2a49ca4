"""The clinic's database: patients and their sessions, through SQLAlchemy 2 with Alembic migrations.

SQLite by default, a file under the user's data folder (``default_url()``), created on first
use; any SQLAlchemy URL (``postgresql+psycopg://...``) for a clinic's server. ``open_db(url)``
checks the database before anything is written and brings its schema to the newest migration
(shipped in ``clinic/migrations``): a database from an older version is migrated in place; one
that is not a database, is damaged, or holds tables that are not this schema raises ``DbError``
(one line) and is left exactly as it was.

SQLite is put in WAL mode (once the file is known to be ours) and every connection has a busy
timeout, so two sessions recording at once (two processes) both get their rows in: writers wait
for each other instead of failing. Two first runs migrating the same new file take turns on an
exclusive lock of ``DB.lock`` beside it; on PostgreSQL they take turns on an advisory lock
(``upgrade``). Both backends are tested for real (``tests/clinic/test_postgres.py`` starts a
throwaway PostgreSQL server).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    create_engine,
    event,
    inspect,
    text,
)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import (
    ArgumentError,
    DatabaseError,
    NoSuchModuleError,
    OperationalError,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

__all__ = [
    "HEAD",
    "PATIENT_ID_RE",
    "Base",
    "DbError",
    "Patient",
    "SessionRecord",
    "UtcDateTime",
    "default_url",
    "open_db",
    "shown_url",
]

HEAD = "0002"
MIGRATIONS = Path(__file__).with_name("migrations")
PATIENT_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
SQLITE_MAGIC = b"SQLite format 3\x00"
BUSY_TIMEOUT_MS = 30000


class DbError(RuntimeError):
    """The database cannot be used as it is; the message is one line."""


class UtcDateTime(TypeDecorator[dt.datetime]):
    """A point in time, stored in UTC and read back UTC-aware, on every backend.

    ``DateTime(timezone=True)`` keeps the zone on PostgreSQL but SQLite has no zone type:
    SQLAlchemy writes the digits and reads them back naive, so a time in another zone would be
    stored as a different instant and sessions would sort wrongly. Here a time is converted to
    UTC before it is written (a naive one is refused: its zone is unknown) and every value read
    is UTC-aware. The column is still ``DateTime(timezone=True)``: no migration."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        if not isinstance(value, dt.datetime) or value.tzinfo is None or value.utcoffset() is None:
            raise ValueError(f"{value!r}: a stored time must be timezone-aware (e.g. datetime.now(UTC))")
        utc = value.astimezone(dt.UTC)
        return utc.replace(tzinfo=None) if dialect.name == "sqlite" else utc

    def process_result_value(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON}


class Patient(Base):
    __tablename__ = "patients"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(UtcDateTime())
    sessions: Mapped[list[SessionRecord]] = relationship(back_populates="patient", order_by="SessionRecord.started_at")


class SessionRecord(Base):
    """One recorded session: who, when, what was run, and what came out of it."""

    __tablename__ = "sessions"
    __table_args__ = (Index("ix_sessions_patient_started", "patient_id", "started_at"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    patient_id: Mapped[str] = mapped_column(ForeignKey("patients.id"), index=False)
    started_at: Mapped[dt.datetime] = mapped_column(UtcDateTime())
    source: Mapped[str] = mapped_column(String(32), default="demo")  # demo | watch | operator | experiment
    scenario: Mapped[str] = mapped_column(String(500), default="")
    profile: Mapped[str] = mapped_column(String(500), default="")  # the simulated patient, "" for a person
    seed: Mapped[int | None] = mapped_column(Integer, nullable=True)
    duration_s: Mapped[float] = mapped_column(Float, default=0.0)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)  # the effective configuration
    calibration: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    recording_path: Mapped[str] = mapped_column(String(1000), default="")
    report_path: Mapped[str] = mapped_column(String(1000), default="")
    # migration 0002
    estimates: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    model_dir: Mapped[str] = mapped_column(String(1000), default="", server_default="")
    patient: Mapped[Patient] = relationship(back_populates="sessions")


def default_url() -> str:
    """``sqlite:///$XDG_DATA_HOME/pacavatar/clinic.db`` (``~/.local/share`` when unset)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return f"sqlite:///{Path(base) / 'pacavatar' / 'clinic.db'}"


def shown_url(url: str | None) -> str:
    """The database URL as it may be printed or logged: its password hidden
    (``postgresql+psycopg://clinic:***@host/db``); the default URL when None."""
    url = url or default_url()
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return url


def _sqlite_file(url: str) -> Path | None:
    u = make_url(url)
    if u.get_backend_name() != "sqlite" or not u.database or u.database == ":memory:":
        return None
    return Path(u.database)


def _check_sqlite_file(path: Path) -> None:
    if not path.exists():
        return
    if path.is_dir():
        raise DbError(f"{path}: is a folder, not a database")
    size = path.stat().st_size
    if size == 0:
        return  # an empty file is a new SQLite database
    with open(path, "rb") as fh:
        head = fh.read(100)
    if not head.startswith(SQLITE_MAGIC):
        raise DbError(f"{path}: not an SQLite database (left untouched)")
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    pages = int.from_bytes(head[28:32], "big")
    wal = path.with_name(path.name + "-wal")
    if page and pages and size < page * pages and not (wal.exists() and wal.stat().st_size > 0):
        raise DbError(f"{path}: truncated ({size} of {page * pages} bytes; left untouched)")


def _engine(url: str) -> Engine:
    try:
        u = make_url(url)
    except ArgumentError:
        raise DbError(f"--db {url!r}: not a database URL (e.g. sqlite:///clinic.db)") from None
    shown = shown_url(url)
    kw: dict[str, Any] = {}
    if u.get_backend_name() == "sqlite":
        kw["connect_args"] = {"timeout": BUSY_TIMEOUT_MS / 1000.0}
    try:
        eng = create_engine(u, **kw)
    except ImportError as exc:  # the backend's driver: psycopg for postgresql+psycopg://
        hint = " (pip install 'pacavatar[postgres]')" if u.get_backend_name() == "postgresql" else ""
        raise DbError(f"--db {shown!r}: cannot open ({exc}){hint}") from None
    except (NoSuchModuleError, ArgumentError) as exc:
        raise DbError(f"--db {shown!r}: cannot open ({exc})") from None
    if u.get_backend_name() == "sqlite":

        @event.listens_for(eng, "connect")
        def _pragmas(dbapi_conn: Any, _rec: Any) -> None:
            cur = dbapi_conn.cursor()
            cur.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
            cur.execute("PRAGMA foreign_keys = ON")
            cur.close()

    return eng


def _alembic_config(conn: Any) -> Any:
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.attributes["connection"] = conn
    return cfg


PG_MIGRATION_LOCK = 0x70616361  # "paca": the advisory lock key of a PostgreSQL database's migrations


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Apply the shipped migrations up to ``revision`` (in one transaction).

    On PostgreSQL the transaction first takes an advisory lock, held until it commits: two
    programs migrating a new database at once would otherwise both create the tables, and the
    second would fail on the first's (``duplicate key ... pg_type_typname_nsp_index``). The one
    that waited then reads the version the other committed and has nothing left to do."""
    from alembic import command

    with engine.begin() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": PG_MIGRATION_LOCK})
        command.upgrade(_alembic_config(conn), revision)


@contextlib.contextmanager
def _migration_lock(path: Path | None) -> Iterator[None]:
    """One migrating process at a time on an SQLite file (its DDL commits statement by statement,
    so two first runs would trip over each other's tables): an exclusive lock on ``DB.lock``.
    A server database migrates in one transaction, under an advisory lock on PostgreSQL (``upgrade``)."""
    if path is None:
        yield
        return
    import fcntl

    with open(path.with_name(path.name + ".lock"), "a+b") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _current_revision(engine: Engine) -> tuple[str | None, set[str]]:
    tables = set(inspect(engine).get_table_names())
    if "alembic_version" not in tables:
        return None, tables
    with engine.connect() as conn:
        rows = conn.execute(text("SELECT version_num FROM alembic_version")).all()
    return (rows[0][0] if rows else None), tables


def _known_revisions() -> list[str]:
    return sorted(p.name.split("_", 1)[0] for p in (MIGRATIONS / "versions").glob("[0-9]*.py"))


def _verify(engine: Engine) -> None:
    insp = inspect(engine)
    for table in Base.metadata.sorted_tables:
        have = {c["name"] for c in insp.get_columns(table.name)}
        missing = sorted({c.name for c in table.columns} - have)
        if missing:
            raise DbError(f"table {table.name} lacks columns {', '.join(missing)}: not this program's schema")


def open_db(url: str | None = None, *, create: bool = True) -> Engine:
    """An engine on a checked database at the newest schema (migrated if older)."""
    url = url or default_url()
    shown = shown_url(url)
    path = _sqlite_file(url)
    if path is not None:
        _check_sqlite_file(path)
        if not path.exists():
            if not create:
                raise DbError(f"{path}: no such database")
            path.parent.mkdir(parents=True, exist_ok=True)
    engine = _engine(url)
    try:
        if path is not None:
            with engine.connect() as conn:
                ok = conn.execute(text("PRAGMA quick_check")).scalar()
            if ok != "ok":
                raise DbError(f"{path}: damaged ({ok}; left untouched)")
        rev, tables = _current_revision(engine)
        if rev is None and tables - {"alembic_version"}:
            raise DbError(
                f"{shown}: holds tables ({', '.join(sorted(tables)[:5])}) but no pacavatar schema version; "
                "left untouched"
            )
        if rev is not None and rev not in _known_revisions():
            raise DbError(f"{shown}: schema version {rev} is not one this program knows (written by a newer version?)")
        if rev == HEAD:
            _verify(engine)
        # Only now, the database being ours (or new), is anything written: WAL (persistent in the
        # file, so two recording sessions can write at once), then the missing migrations.
        if rev != HEAD:
            with _migration_lock(path):
                if path is not None:
                    with engine.connect() as conn:
                        conn.exec_driver_sql("PRAGMA journal_mode = WAL")
                if _current_revision(engine)[0] != HEAD:  # another process may have done it meanwhile
                    upgrade(engine)
            _verify(engine)
    except (OperationalError, DatabaseError) as exc:
        engine.dispose()
        msg = str(exc.orig) if getattr(exc, "orig", None) is not None else str(exc)
        raise DbError(f"{shown}: cannot use the database ({msg.splitlines()[0]}; left untouched)") from None
    except DbError:
        engine.dispose()
        raise
    return engine


def session(engine: Engine) -> Session:
    return Session(engine, expire_on_commit=False)


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)
