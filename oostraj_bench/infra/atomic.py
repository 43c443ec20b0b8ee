"""Atomic writes: a reader sees either the old file/directory or the complete new one.

Files are written to a temporary sibling, flushed to disk and renamed over the target; a
directory is built in a temporary sibling and renamed into place. Temporaries are named
``.{target}.{pid}.{random}.tmp`` (``.old`` for a directory being replaced), ``pid`` being the
writer's process id: a process killed mid-write leaves one behind, and the next atomic write
to the same target removes those whose owner is no longer alive (:func:`sweep_stale`).

What lands at the target has the permissions a plain ``open``/``mkdir`` would give it under
the process's umask (0o666 or 0o777 less the umask), not the 0600/0700 of ``tempfile``.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import errno

from oostraj_bench.infra.errors import ConfigError, StorageError

# The part of a temporary's name after ``.{target}.`` and before ``.tmp``/``.old``: the owner's
# pid, a dot and tempfile's random letters (which never contain a dot).
_OWNED = re.compile(r"(\d+)\.[A-Za-z0-9_]+")
_SUFFIXES = (".tmp", ".old")


def current_umask() -> int:
    """The process's umask, read without changing it where Linux's /proc allows.

    Elsewhere it is set and restored at once, to the most restrictive value in between (a file
    another thread creates meanwhile is private rather than world-writable).
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o777)
    os.umask(old)
    return old


def umask_mode(is_dir: bool) -> int:
    """The mode a plain create gives under the current umask: 0o777 (directory) or 0o666 (file) less it."""
    return (0o777 if is_dir else 0o666) & ~current_umask()


def apply_umask(path: str | Path, is_dir: bool) -> None:
    """Give ``path`` (made by ``mkstemp``/``mkdtemp``: 0600/0700) the mode a plain create would."""
    os.chmod(path, umask_mode(is_dir))


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (another user's counts as alive)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat[stat.rindex(")") + 2:][:1] not in ("Z", "X")


def temp_prefix(target: Path) -> str:
    """The name prefix of this process's temporaries for ``target``: ``.{name}.{pid}.``."""
    return f".{target.name}.{os.getpid()}."


def stale_temporaries(target: str | Path) -> list[Path]:
    """Temporaries of atomic writes to ``target`` (siblings ``.{name}.{pid}.*.tmp``/``.old``) whose owner is dead."""
    t = Path(target)
    prefix = f".{t.name}."
    try:
        entries = [e.name for e in os.scandir(t.parent)]
    except (FileNotFoundError, NotADirectoryError):
        return []
    out = []
    for name in entries:
        if not name.startswith(prefix) or not name.endswith(_SUFFIXES):
            continue
        m = _OWNED.fullmatch(name[len(prefix):-4])
        if m and not process_alive(int(m.group(1))):
            out.append(t.parent / name)
    return sorted(out)


def _restore_old(old: Path, target: Path) -> None:
    """Put back the previous directory kept in ``old/d`` when ``target`` is missing (a kill between the renames)."""
    if (old / "d").is_dir() and not os.path.lexists(target):
        with contextlib.suppress(OSError):
            os.replace(old / "d", target)


def sweep_stale(target: str | Path) -> list[Path]:
    """Remove :func:`stale_temporaries` of ``target``; return them.

    A stale ``.old`` whose target is missing holds the previous directory (its writer was killed
    between moving it aside and renaming the new one in): that one is moved back to ``target``.
    """
    t = Path(target)
    stale = stale_temporaries(t)
    for p in stale:
        if p.name.endswith(".old"):
            _restore_old(p, t)
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(p)
    return stale


#: The errors of a disk that refuses a write: full, over a quota or a file-size limit, read-only.
DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS})


def storage_error(exc: BaseException, target: Path) -> StorageError | None:
    """The one-line :class:`StorageError` for a write to ``target`` that the disk refused, None for
    any other exception."""
    if isinstance(exc, OSError) and exc.errno in DISK_ERRNOS:
        return StorageError(f"{target}: not written: {exc.strerror or errno.errorcode.get(exc.errno)} "
                            f"(nothing was written in its place; what was there is kept)")
    return None


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary sibling + fsync + rename).

    The file gets the umask's mode; stale temporaries of ``path`` (from killed writers) are removed.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(p)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(p), suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), umask_mode(is_dir=False))
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        full = storage_error(exc, p)
        if full is not None:
            raise full from None
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def save_figure_atomic(fig, path: str | Path) -> Path:
    """Save a matplotlib figure as PNG at ``path`` atomically and close it; return the path.

    Only a ``.png`` path is accepted (the bytes are PNG whatever the name): any other suffix is
    a :class:`~oostraj_bench.infra.errors.ConfigError`, and nothing is written.
    """
    import matplotlib.pyplot as plt

    from oostraj_bench.infra.errors import ConfigError

    out = Path(path)
    if out.suffix.lower() != ".png":
        plt.close(fig)
        raise ConfigError(f"{out}: expected a .png path (figures are written as PNG only)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    try:
        fig.savefig(tmp, format="png")
        os.replace(tmp, out)
    finally:
        plt.close(fig)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return out


def occupied(path: str | Path) -> bool:
    """Whether ``path`` holds something: a file, a link, or a directory with entries (an empty
    directory is free to write into)."""
    p = Path(path)
    if not os.path.lexists(p):
        return False
    return not (p.is_dir() and not p.is_symlink() and not any(p.iterdir()))


def check_replaceable(path: str | Path, recognise: Callable[[Path], bool], what: str) -> None:
    """Refuse, in one line, to replace ``path`` unless it is free (:func:`occupied`) or a
    directory ``recognise`` says this kind of command wrote (a ``what``): ``--overwrite`` never
    deletes what the command did not write."""
    p = Path(path)
    if not occupied(p):
        return
    if p.is_dir() and not p.is_symlink() and recognise(p):
        return
    kind = "a link" if p.is_symlink() else "a directory" if p.is_dir() else "a file"
    raise ConfigError(f"--out {p}: {kind}, not {what} oostraj wrote; --overwrite replaces nothing else "
                      f"(move it away or choose another --out)")


@contextlib.contextmanager
def atomic_directory(path: str | Path, overwrite: bool = False,
                     recognise: Callable[[Path], bool] | None = None, what: str = "a directory") -> Iterator[Path]:
    """Yield a temporary sibling directory; on success rename it to ``path``.

    On any exception the temporary directory is removed and ``path`` is left as it was. With
    ``overwrite`` an existing ``path`` is replaced (the old one is moved aside first, then
    deleted) where ``recognise(path)`` says it is ``what`` (:func:`check_replaceable`: anything
    else is refused in one line, never deleted), otherwise an existing ``path`` raises
    ``FileExistsError``; an empty directory is replaced either way. Stale temporaries of ``path``
    left by killed writers are swept first (:func:`sweep_stale`); the directory gets the umask's
    mode.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(target)
    if occupied(target) and not overwrite:
        raise FileExistsError(f"{target}: already exists")
    if overwrite and recognise is not None:
        check_replaceable(target, recognise, what)
    tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(target), suffix=".tmp", dir=target.parent))
    old: Path | None = None
    try:
        apply_umask(tmp, is_dir=True)
        yield tmp
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=temp_prefix(target), suffix=".old", dir=target.parent))
            os.replace(target, old / "d")
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            _restore_old(old, target)
            shutil.rmtree(old, ignore_errors=True)
        full = storage_error(exc, target)
        if full is not None:
            raise full from None
        raise
