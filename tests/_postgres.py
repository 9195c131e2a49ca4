"""A throwaway PostgreSQL server for the clinic database's tests (``tests/clinic/test_postgres.py``)
and ``bench/bench_clinic.py`` (``from _postgres import ...``).

``PostgresServer().start()`` runs the server binaries of this machine (``initdb`` and ``pg_ctl`` on
the PATH, else the newest ``/usr/lib/postgresql/*/bin``: Debian's ``postgresql`` package, which CI
installs with ``scripts/ci_postgres_setup.sh``): ``initdb`` into a new temporary folder, then
``pg_ctl start`` listening on 127.0.0.1 only, on a free port, with its unix socket in the same
folder (never ``/var/run/postgresql``), password authentication on TCP, fsync off.
``stop()`` stops it (``pg_ctl stop -m fast``, the postmaster killed if that fails) and removes the
folder; a watchdog process does both if the process that started the server dies first.

``initdb`` refuses to run as root (CI and the development machine run as root): there the folder
is given to an unprivileged user (``postgres``, which Debian's package creates, else ``nobody``)
and both programs run as that user (``subprocess`` ``user=``/``group=``: no ``sudo``/``runuser``
needed).

``unavailable()`` says why no server can be started here (no binaries, no ``psycopg``), or None.
Where it says something the tests skip, naming it, unless ``required()``: in CI (``CI`` set, or
``PACAVATAR_REQUIRE_POSTGRES=1`` as ``.ci/run`` sets it) a missing server is a failure, so a
broken install cannot turn the PostgreSQL tests into skips.
"""

from __future__ import annotations

import contextlib
import os
import pwd
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["PostgresServer", "find_bindir", "required", "unavailable"]

USER = "pacavatar"
START_TIMEOUT_S = 60


def required() -> bool:
    """CI must run the PostgreSQL tests: a missing server fails them instead of skipping them."""
    return bool(os.environ.get("CI")) or os.environ.get("PACAVATAR_REQUIRE_POSTGRES") == "1"


def find_bindir() -> Path | None:
    """The folder of ``initdb``, ``pg_ctl`` and ``postgres``: the PATH's, else the newest Debian one."""
    on_path = shutil.which("initdb")
    if on_path and shutil.which("pg_ctl"):
        d = Path(on_path).resolve().parent
        if (d / "pg_ctl").exists() and (d / "postgres").exists():
            return d

    def version(p: Path) -> tuple[int, ...]:
        return tuple(int(x) for x in re.findall(r"\d+", p.parent.name)) or (0,)

    found = [
        p for p in Path("/usr/lib/postgresql").glob("*/bin") if (p / "initdb").exists() and (p / "pg_ctl").exists()
    ]
    return max(found, key=version) if found else None


def unavailable() -> str | None:
    """Why no throwaway server can run here, or None."""
    if find_bindir() is None:
        return (
            "no PostgreSQL server binaries (initdb, pg_ctl: Debian's postgresql package, "
            "bash scripts/ci_postgres_setup.sh installs it)"
        )
    try:
        import psycopg  # noqa: F401
    except ImportError:
        return "psycopg is not installed (pip install -e '.[test]')"
    return None


WATCHDOG = """
import os, shutil, signal, sys, time
parent, folder = int(sys.argv[1]), sys.argv[2]
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # stop() ended the server itself
while True:
    try:
        os.kill(parent, 0)
    except ProcessLookupError:
        break
    time.sleep(0.5)
try:  # the process that started the server died without stopping it: an immediate shutdown
    pid = int(open(os.path.join(folder, "data", "postmaster.pid")).readline())
    os.kill(pid, signal.SIGQUIT)
    for _ in range(50):
        os.kill(pid, 0)
        time.sleep(0.1)
    os.kill(pid, signal.SIGKILL)
except (OSError, ValueError):
    pass
shutil.rmtree(folder, ignore_errors=True)
"""
"""Run beside the server: if the process that started it is killed (a test run stopped with
SIGKILL or SIGTERM, which skip the fixtures' teardown), the server and its folder go with it."""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _reachable_by_others(folder: Path) -> bool:
    """Whether every folder above ``folder`` lets another user through (o+x)."""
    return all(p.stat().st_mode & 0o001 for p in [folder, *folder.parents])


class PostgresServer:
    """One throwaway server; ``url(db)`` is an SQLAlchemy URL (psycopg 3) on it."""

    def __init__(self, bindir: Path | None = None) -> None:
        self.bindir = bindir or find_bindir()
        if self.bindir is None:
            raise RuntimeError(unavailable() or "no PostgreSQL server binaries")
        self.folder: Path | None = None
        self.port = 0
        self.password = secrets.token_hex(16)
        self._as: dict[str, Any] = {}
        self._watchdog: subprocess.Popen[bytes] | None = None
        self.version = ""

    # -- running the server's programs ---------------------------------------------------------------
    def _run(
        self, *args: str, check: bool = True, timeout: float = START_TIMEOUT_S
    ) -> subprocess.CompletedProcess[str]:
        assert self.folder is not None and self.bindir is not None
        env = {k: v for k, v in os.environ.items() if not k.startswith("PG")}
        env.update(HOME=str(self.folder), LC_ALL="C", LANG="C")
        r = subprocess.run(
            [str(self.bindir / args[0]), *args[1:]],
            cwd=self.folder,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            **self._as,
        )
        if check and r.returncode != 0:
            raise RuntimeError(f"{args[0]} failed ({r.returncode}): {(r.stderr or r.stdout).strip()[-800:]}")
        return r

    def start(self) -> PostgresServer:
        parent = Path(tempfile.gettempdir())
        if os.geteuid() == 0 and not _reachable_by_others(parent):
            parent = Path("/tmp")
        self.folder = Path(tempfile.mkdtemp(prefix="pacavatar-pg-", dir=parent))
        try:
            if os.geteuid() == 0:  # initdb refuses root: the server runs as an unprivileged user
                try:
                    who = pwd.getpwnam("postgres")
                except KeyError:
                    who = pwd.getpwnam("nobody")
                os.chown(self.folder, who.pw_uid, who.pw_gid)
                self._as = {"user": who.pw_uid, "group": who.pw_gid, "extra_groups": []}
            pwfile = self.folder / "pw"
            pwfile.write_text(self.password + "\n")
            if self._as:
                os.chown(pwfile, self._as["user"], self._as["group"])
            pwfile.chmod(0o600)
            self._run(
                "initdb",
                "-D",
                str(self.folder / "data"),
                "-U",
                USER,
                f"--pwfile={pwfile}",
                "--auth-host=scram-sha-256",
                "--auth-local=trust",  # the socket is in the server user's 0700 folder
                "-E",
                "UTF8",
                "--locale=C",
                "--no-sync",
            )
            pwfile.unlink()
            self.version = self._run("postgres", "--version").stdout.strip()
            last = ""
            for _ in range(3):  # a free port can be taken between the probe and the bind: try another
                self.port = _free_port()
                opts = (
                    f"-c listen_addresses=127.0.0.1 -p {self.port} -c unix_socket_directories={self.folder} "
                    "-c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=40"
                )
                r = self._run(
                    "pg_ctl",
                    "-D",
                    str(self.folder / "data"),
                    "-l",
                    str(self.folder / "server.log"),
                    "-o",
                    opts,
                    "-w",
                    "-t",
                    str(START_TIMEOUT_S),
                    "start",
                    check=False,
                )
                if r.returncode == 0:
                    self._watchdog = subprocess.Popen(
                        [sys.executable, "-c", WATCHDOG, str(os.getpid()), str(self.folder)],
                        start_new_session=True,  # not in the test run's process group: it outlives a kill of it
                        stdin=subprocess.DEVNULL,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                    )
                    return self
                log = self.folder / "server.log"
                last = log.read_text(errors="replace")[-800:] if log.exists() else (r.stderr or r.stdout)
            raise RuntimeError(f"pg_ctl start failed: {last.strip()}")
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        if self.folder is None:
            return
        data = self.folder / "data"
        if (data / "postmaster.pid").exists():
            r = self._run("pg_ctl", "-D", str(data), "-m", "fast", "-w", "-t", "30", "stop", check=False)
            if r.returncode != 0 and (data / "postmaster.pid").exists():
                with contextlib.suppress(OSError, ValueError, IndexError):
                    pid = int((data / "postmaster.pid").read_text().split()[0])
                    os.kill(pid, signal.SIGKILL)
                    time.sleep(0.2)
        shutil.rmtree(self.folder, ignore_errors=True)
        self.folder = None
        if self._watchdog is not None:
            self._watchdog.terminate()
            self._watchdog.wait(timeout=10)
            self._watchdog = None

    # -- using it -----------------------------------------------------------------------------------
    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://{USER}:{self.password}@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        """A new empty database; its URL."""
        import psycopg

        if not re.fullmatch(r"[a-z_][a-z0-9_]{0,62}", name):
            raise ValueError(f"database name {name!r}")
        with psycopg.connect(self.url().replace("+psycopg", ""), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def __enter__(self) -> PostgresServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
