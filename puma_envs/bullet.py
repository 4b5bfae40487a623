"""PyBullet, imported and connected quietly.

PyBullet's C module prints a ``pybullet build time`` banner on stderr when it is
imported and an ``argv[0]=`` line on stdout on every connect, straight to the file
descriptors, so every process and worker would print them. They go to
``/dev/null`` here; everything else, Python's own output and tracebacks included,
is untouched.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet(fds: tuple[int, ...] = (1,)) -> Iterator[None]:
    """Send what C code writes to these file descriptors to /dev/null for the block."""
    sys.stdout.flush()
    sys.stderr.flush()
    libc = ctypes.CDLL(None)
    saved = [os.dup(fd) for fd in fds]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(devnull, fd)
        yield
    finally:
        libc.fflush(None)  # C's buffered output belongs to the block, not to what follows
        for fd, copy in zip(fds, saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


with quiet((1, 2)):
    import pybullet
    from pybullet_utils import bullet_client


def connect(mode: int = pybullet.DIRECT) -> bullet_client.BulletClient:
    """A new PyBullet client (``pybullet.DIRECT`` or ``pybullet.GUI``), without the connect line."""
    with quiet((1,)):
        return bullet_client.BulletClient(connection_mode=mode)


__all__ = ["bullet_client", "connect", "pybullet", "quiet"]
