"""Writing output files so that a crash, a kill or a full disk never leaves a half-written one.

* `write_atomic` writes a file under a temporary name beside it and renames it into place: the file
  is either the old one or the new one, and the temporary file is removed if the write fails.
* `write_memmap` writes a TensorDict as memory-mapped files with their space reserved first. A
  write into a memory map past the free space of a disk is not an error the program can catch: the
  kernel kills the process with SIGBUS. Reserving the space with `posix_fallocate` turns a full disk
  into an `OSError` (ENOSPC) before anything is mapped.
* `take_lock` and `locked` let one process at a time write into a folder: an exclusive `flock` on a
  lock file, which the kernel releases when the holder and the workers it forked are gone, however
  they end (kill -9 included), so a lock never outlives its holder.
"""

from __future__ import annotations

import errno
import fcntl
import io
import os
import re
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch
from tensordict import TensorDict

#: The errors a disk gives for a write it refuses, as the command line reports them.
WRITE_ERRNOS = (errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EFBIG)
#: The lock file `locked` takes in the folder it guards.
LOCK_NAME = ".lock"


class FolderLocked(RuntimeError):
    """Another process holds the lock of a folder this one would write into."""


def temporary_path(path: Path) -> Path:
    """Where `write_atomic` writes `path` before renaming it into place."""
    return path.with_name(path.name + ".tmp")


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """Write `data` to `path` atomically: to a temporary file beside it, then renamed over it."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        if err.filename is None:  # a refused write names no file
            raise OSError(err.errno, err.strerror, str(path)) from None
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def check_writable(path: str | Path) -> None:
    """Create `path`'s folder and create and remove its temporary file, so that a folder that refuses
    writes fails with OSError before the work whose result would go there."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(path)
    with open(tmp, "wb"):
        pass
    tmp.unlink()


def torch_bytes(obj: object) -> bytes:
    """`torch.save(obj)` as bytes. torch writes files through its own C++ writer, which reports a full
    disk as a RuntimeError; writing the bytes from Python gives the OSError instead."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def write_memmap(td: TensorDict, folder: str | Path) -> None:
    """`td.memmap_(folder)`, with the files' space reserved before the data goes into the maps, so that
    a full disk raises OSError (ENOSPC) instead of killing the process with SIGBUS."""
    folder = Path(folder)
    try:
        empty = td.memmap_like(folder)
    except RuntimeError as err:
        # torch's file mapper reports a refused write as RuntimeError("...: <strerror> (<errno>)").
        code = re.search(r"\((\d+)\)\s*$", str(err))
        if code is None:
            raise
        raise OSError(int(code[1]), os.strerror(int(code[1])), str(folder)) from None
    if hasattr(os, "posix_fallocate"):
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            fd = os.open(path, os.O_RDWR)
            try:
                size = os.fstat(fd).st_size
                if size:
                    os.posix_fallocate(fd, 0, size)
            except OSError as err:
                raise OSError(err.errno, err.strerror, str(path)) from None
            finally:
                os.close(fd)
    empty.update_(td)


@contextmanager
def removed_on_error(*paths: Path) -> Iterator[None]:
    """Remove `paths` (files or folders) if the block raises, then let the error go on."""
    try:
        yield
    except BaseException:
        for path in paths:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        raise


def take_lock(path: Path, doing: str, error: type[FolderLocked] = FolderLocked) -> int:
    """Take the exclusive lock `path` (a file, created with its folder if need be) and return its
    file descriptor; the lock lasts while the descriptor is open here or in a process forked from
    here. Raises `error` naming the holder's pid, `doing` (e.g. "training into") and the folder if
    another process holds it."""
    for _ in range(5):
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except FileNotFoundError:  # a holder that finished removed the folder: look again
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip()
            os.close(fd)
            who = f"process {holder}" if holder.isdigit() else "process"
            raise error(
                f"another {who} is {doing} {path.parent} (it holds {path}); wait for it to finish, "
                "or stop it and run again to resume"
            ) from None
        # A holder that finished removed the lock file after we opened it: lock the new one.
        try:
            current = os.stat(path).st_ino
        except FileNotFoundError:
            current = None
        if current != os.fstat(fd).st_ino:
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        return fd
    raise error(f"could not lock {path}: other processes keep replacing it")


@contextmanager
def locked(folder: Path, doing: str) -> Iterator[None]:
    """Hold the lock `folder/.lock` (`take_lock`) for the block."""
    fd = take_lock(folder / LOCK_NAME, doing)
    try:
        yield
    finally:
        os.close(fd)
