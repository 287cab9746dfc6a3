"""A throwaway PostgreSQL cluster: initdb + pg_ctl in a temporary folder, on a free
localhost port, trust authentication, no fsync. As root the server runs as the
`postgres` system user (initdb refuses root)."""

import os
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import psycopg

SERVER_USER = "postgres"
POSTGRES_LIB = Path("/usr/lib/postgresql")


def server_bindir() -> Path:
    """The bin folder of the newest installed PostgreSQL server."""
    found = sorted(
        (path.parent for path in POSTGRES_LIB.glob("*/bin/initdb")),
        key=lambda bindir: int(bindir.parent.name),
    )
    if not found:
        raise RuntimeError(
            f"no PostgreSQL server under {POSTGRES_LIB}: "
            "`make postgres` installs Debian's postgresql package"
        )
    return found[-1]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class PostgresServer:
    """Start with `start()`, make databases with `create_database()`, end with `stop()`."""

    def __init__(self) -> None:
        self.bindir = server_bindir()
        self.root = Path(tempfile.mkdtemp(prefix="flexlab-pg-"))
        self.datadir = self.root / "data"
        self.port = free_port()
        self._as_server_user = ["runuser", "-u", SERVER_USER, "--"] if os.geteuid() == 0 else []

    def _run(self, tool: str, *args: str) -> None:
        command = [*self._as_server_user, str(self.bindir / tool), *args]
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            raise RuntimeError(f"{tool} failed ({result.returncode}): {result.stderr.strip()}")

    def _pg_ctl(self, *args: str) -> None:
        self._run("pg_ctl", "-D", str(self.datadir), *args)

    def start(self) -> None:
        """Create the cluster and start the server; on failure, remove it and say why."""
        log = self.root / "server.log"
        options = (
            f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.root} "
            "-c fsync=off -c synchronous_commit=off -c full_page_writes=off"
        )
        try:
            if self._as_server_user:
                shutil.chown(self.root, SERVER_USER)
            self._run("initdb", "-D", str(self.datadir), "-U", "postgres", "--auth=trust",
                      "--encoding=UTF8", "--no-sync", "--no-instructions")  # fmt: skip
            self._pg_ctl("-l", str(log), "-o", options, "-w", "start")
        except RuntimeError as error:
            server_log = log.read_text() if log.exists() else ""
            shutil.rmtree(self.root, ignore_errors=True)
            raise RuntimeError(f"{error}\n{server_log}".strip()) from None

    def stop(self) -> None:
        try:
            self._pg_ctl("-m", "fast", "-w", "stop")
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

    def url(self, database: str = "postgres") -> str:
        """A SQLAlchemy URL (psycopg 3 driver) for `database` on this server."""
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        """Create an empty database; return its URL."""
        dsn = f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres"
        with psycopg.connect(dsn, autocommit=True) as connection:
            connection.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)
