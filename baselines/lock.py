"""One writer per output directory: an advisory lock held while a run appends records or checkpoints."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_FILE = ".lock"


class DirectoryBusyError(RuntimeError):
    """Another process holds the output directory's lock."""


@contextmanager
def exclusive(directory: str | Path, *, wait: bool = False) -> Iterator[None]:
    """Hold ``directory/.lock`` for the block, or fail at once if another run holds it.

    The lock is ``flock``'s: the kernel drops it when its holder exits, however it
    exits, so a killed run never leaves the directory locked.

    Args:
        directory: The directory to hold (created if missing).
        wait: Wait for the holder to let go instead of failing: for a short section that
            processes sharing the directory take in turn.

    Raises:
        DirectoryBusyError: If another process (or another open in this one) holds it and
            ``wait`` is false; the message names the directory and the holder's pid.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise DirectoryBusyError(
                f"{directory} is in use by another run (pid {holder}); wait for it, or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)
