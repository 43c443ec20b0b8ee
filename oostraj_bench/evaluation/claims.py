"""Claims: one ``run-plan`` at a time fits a given entry of a results directory.

Before it fits an entry, a ``run-plan`` claims it: it creates ``RESULTS/.claims/RECORD.claim``
with ``O_EXCL`` (so of two processes exactly one succeeds) holding its host and pid, and removes
it once the record is written (records themselves are written atomically, so none is ever torn).
A second ``run-plan`` on the same directory skips the entries another live process holds and
says so; a claim whose process is gone (``kill -9``, a crash, a lost machine on this host) is
stale and taken over by the next run, which then fits the entry again from the start.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from oostraj_bench.infra.atomic import process_alive

CLAIMS_DIR = ".claims"
#: A claim file still empty after this many seconds was left by a process killed between its
#: creation and its first write: stale.
EMPTY_GRACE_S = 60.0


@dataclass(frozen=True)
class Owner:
    """Who holds a claim: a host name and a process id there."""

    host: str
    pid: int

    def alive(self) -> bool:
        """Whether the owner may still be running (another host's process is taken as alive)."""
        return self.host != socket.gethostname() or process_alive(self.pid)

    def __str__(self) -> str:
        return f"pid {self.pid}" if self.host == socket.gethostname() else f"pid {self.pid} on {self.host}"


def claim_path(record_path: Path) -> Path:
    """The claim file of the record ``record_path`` (in its results directory)."""
    return record_path.parent / CLAIMS_DIR / f"{record_path.name}.claim"


def read_owner(path: Path) -> Owner | None:
    """The owner written in claim file ``path``; None where it is missing, empty or unreadable."""
    try:
        host, pid = path.read_text(encoding="utf-8").split()
        return Owner(host, int(pid))
    except (OSError, ValueError):
        return None


def _stale(path: Path) -> bool:
    owner = read_owner(path)
    if owner is None:
        try:
            return time.time() - path.stat().st_mtime > EMPTY_GRACE_S
        except FileNotFoundError:
            return True
    return not owner.alive()


def try_claim(record_path: Path) -> Owner | None:
    """Claim the entry of ``record_path`` for this process. Returns None when claimed (or already
    ours), else the live owner that holds it. A stale claim is moved aside (atomically, so one
    process only takes it over) and claimed afresh."""
    path = claim_path(record_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    me = Owner(socket.gethostname(), os.getpid())
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileNotFoundError:   # another run-plan removed the emptied claims directory just now
            path.parent.mkdir(parents=True, exist_ok=True)
            continue
        except FileExistsError:
            owner = read_owner(path)
            if owner == me:
                return None
            if not _stale(path):
                return owner or Owner("?", -1)
            aside = path.with_name(f"{path.name}.stale-{me.pid}")
            with contextlib.suppress(FileNotFoundError):
                os.replace(path, aside)
                os.unlink(aside)
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(f"{me.host} {me.pid}\n")
        return None
    return read_owner(path) or Owner("?", -1)


def release(record_path: Path) -> None:
    """Remove this process's claim on ``record_path`` (nothing where it holds none)."""
    path = claim_path(record_path)
    if read_owner(path) == Owner(socket.gethostname(), os.getpid()):
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        with contextlib.suppress(OSError):   # the claims directory goes with its last claim
            path.parent.rmdir()
