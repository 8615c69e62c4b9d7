"""One process at a time in a piece of work that several may start together.

Builds of the FMUs into one folder, and compilations of the math core into the cache, are
each done by one process while the others wait and then use its result: four ``tmr-cosim
run`` started together after a block changed must not write the same files at once.  The
lock is an ``flock`` on a file that stays (``.tmr-build.lock``): the kernel gives it to one
open file at a time and drops it when its process dies, so a killed build leaves no lock
behind and there is no pid to read and check.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

#: the lock file of a folder
LOCK_NAME = ".tmr-build.lock"
#: the folders whose lock this process's parent holds for it (os.pathsep-separated)
HELD_ENV = "TMR_BUILD_LOCK_HELD"


def _held_by_parent(folder: Path) -> bool:
    held = os.environ.get(HELD_ENV, "")
    return str(folder.resolve()) in held.split(os.pathsep) if held else False


@contextlib.contextmanager
def exclusive(folder, waiting=None):
    """The with-block run while this process holds ``folder``'s lock; where another process
    holds it, ``waiting()`` is called once and this one waits for it (a signal still ends the
    wait).  Where the parent process holds it for this one (:func:`child_env`): at once."""
    folder = Path(folder)
    if _held_by_parent(folder):
        yield
        return
    fd = os.open(folder / LOCK_NAME, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if waiting is not None:
                waiting()
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # and the flock with it


def child_env(folder) -> dict:
    """The environment for a child process that works in ``folder`` under this process's
    lock (it would wait for itself otherwise)."""
    env = dict(os.environ)
    held = [p for p in env.get(HELD_ENV, "").split(os.pathsep) if p]
    env[HELD_ENV] = os.pathsep.join(held + [str(Path(folder).resolve())])
    return env


def temporary_name(path: Path) -> Path:
    """A temporary name beside ``path`` that no other process uses at the same time."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")
