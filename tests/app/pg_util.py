"""A throwaway PostgreSQL server for the store's PostgreSQL tests (real server, no mocks).

``pg_cluster`` (session): initdb + ``postgres`` on 127.0.0.1 at a free port, trust auth, in a
temporary directory; stopped (``pg_ctl stop -m fast``) and removed afterwards.
``pg_url`` (function): a fresh, empty database on that server, dropped after the test; yields
``postgresql+psycopg://<user>@127.0.0.1:<port>/<db>``.

PostgreSQL refuses to run as root, so as root the server runs as the ``postgres`` system user
(Debian's postgresql package creates it) or, failing that, a ``pedsafe-pg`` system user created
here. Missing binaries fail the tests with what to install: a skipped database test would hide
that ``DATABASE_URL=postgresql+psycopg://...`` is untested.

Imported explicitly by the tests (no conftest, so the folder stays shared).
"""

from __future__ import annotations

import glob
import itertools
import os
import pwd
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.app.apptest_support import free_port

INSTALL_HINT = "install the PostgreSQL server: apt-get install -y postgresql (and psycopg[binary] in the venv)"
FALLBACK_USER = "pedsafe-pg"
START_TIMEOUT_S = 60.0


def find_bindir() -> Path:
    """The newest Debian PostgreSQL bin dir (``PEDSAFE_PG_BINDIR`` overrides)."""
    override = os.environ.get("PEDSAFE_PG_BINDIR")
    candidates = [override] if override else sorted(
        glob.glob("/usr/lib/postgresql/*/bin"), key=lambda p: int(Path(p).parent.name)
        if Path(p).parent.name.isdigit() else 0)
    for d in reversed(candidates):
        if all((Path(d) / exe).is_file() for exe in ("initdb", "pg_ctl", "postgres")):
            return Path(d)
    pytest.fail(f"PostgreSQL server binaries (initdb, pg_ctl, postgres) not found in "
                f"{override or '/usr/lib/postgresql/*/bin'}; {INSTALL_HINT}", pytrace=False)


def server_user() -> str:
    """Who runs the server: ourselves unless root, else ``postgres`` or a system user we create."""
    if os.geteuid() != 0:
        return pwd.getpwuid(os.geteuid()).pw_name
    for name in ("postgres", FALLBACK_USER):
        try:
            pwd.getpwnam(name)
            return name
        except KeyError:
            pass
    subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", FALLBACK_USER],
                   check=True, capture_output=True)
    return FALLBACK_USER


@dataclass
class Cluster:
    bindir: Path
    user: str
    root: Path  # owned by ``user``: data/, sock/, server.log
    port: int
    proc: subprocess.Popen | None = None

    @property
    def data(self) -> Path:
        return self.root / "data"

    def _as_user(self, *argv: str) -> list[str]:
        return list(argv) if os.geteuid() != 0 else ["runuser", "-u", self.user, "--", *argv]

    def url(self, db: str = "postgres") -> str:
        return f"postgresql+psycopg://{self.user}@127.0.0.1:{self.port}/{db}"

    def dsn(self, db: str = "postgres") -> str:
        """For an independent psycopg connection (not through SQLAlchemy)."""
        return f"host=127.0.0.1 port={self.port} user={self.user} dbname={db}"

    def log_tail(self, n: int = 30) -> str:
        try:
            return "\n".join((self.root / "server.log").read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return "(no server log)"

    def initdb(self) -> None:
        r = subprocess.run(self._as_user(str(self.bindir / "initdb"), "-D", str(self.data), "-U", self.user,
                                         "-A", "trust", "-E", "UTF8", "--locale=C", "--no-sync"),
                           capture_output=True, text=True)
        if r.returncode != 0:
            pytest.fail(f"initdb failed ({r.returncode}):\n{r.stdout}\n{r.stderr}", pytrace=False)

    def start(self) -> None:
        import psycopg

        with open(self.root / "server.log", "ab") as log:  # the server keeps its own copy of the fd
            self.proc = subprocess.Popen(
                self._as_user(str(self.bindir / "postgres"), "-D", str(self.data), "-p", str(self.port),
                              "-k", str(self.root / "sock"), "-c", "listen_addresses=127.0.0.1"),
                stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"postgres exited ({self.proc.returncode}):\n{self.log_tail()}")
            try:
                psycopg.connect(self.dsn(), connect_timeout=2).close()
                return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    self.stop()
                    pytest.fail(f"postgres did not accept connections within {START_TIMEOUT_S:.0f} s:\n"
                                f"{self.log_tail()}", pytrace=False)
                time.sleep(0.05)

    def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            subprocess.run(self._as_user(str(self.bindir / "pg_ctl"), "stop", "-D", str(self.data),
                                         "-m", "fast", "-w"), capture_output=True)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def admin(self, sql: str) -> None:
        import psycopg

        with psycopg.connect(self.dsn(), autocommit=True) as con:
            con.execute(sql)


def start_cluster() -> Cluster:
    bindir = find_bindir()
    try:
        import psycopg  # noqa: F401
    except ImportError:
        pytest.fail(f"psycopg is not installed; {INSTALL_HINT}", pytrace=False)
    user = server_user()
    # Under /tmp (world-traversable), not pytest's tmp_path: the server user must reach its dir.
    root = Path(tempfile.mkdtemp(prefix="pedsafe-pg-"))
    (root / "sock").mkdir()
    if os.geteuid() == 0:
        shutil.chown(root, user)
        shutil.chown(root / "sock", user)
    last: Exception | None = None
    for _ in range(3):  # the free port may be taken between probing and binding
        cluster = Cluster(bindir, user, root, free_port())
        if not cluster.data.exists():
            cluster.initdb()
        try:
            cluster.start()
            return cluster
        except RuntimeError as exc:
            last = exc
    shutil.rmtree(root, ignore_errors=True)
    pytest.fail(f"could not start postgres: {last}", pytrace=False)


@pytest.fixture(scope="session")
def pg_cluster():
    cluster = start_cluster()
    try:
        yield cluster
    finally:
        cluster.stop()
        shutil.rmtree(cluster.root, ignore_errors=True)


_db_numbers = itertools.count(1)


@pytest.fixture
def pg_url(pg_cluster):
    db = f"pedsafe_test_{os.getpid()}_{next(_db_numbers)}"
    pg_cluster.admin(f'CREATE DATABASE "{db}"')
    try:
        yield pg_cluster.url(db)
    finally:
        pg_cluster.admin(f'DROP DATABASE IF EXISTS "{db}" WITH (FORCE)')
