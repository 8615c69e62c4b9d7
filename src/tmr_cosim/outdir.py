"""Output folders that lose nothing: claimed with a lock, never overwritten by surprise, written
in whole rows and atomic files.

- :class:`RunFolder` claims a folder for one run: it refuses a path that is a file or cannot
  be created, a folder another live run holds (a lock file ``flock``ed by that run and naming
  its process id; the lock of a run that died is taken over, by one run only), and a folder that holds an earlier run's results unless
  ``force`` (then this tool's own files are removed first, so no stale figure is left beside new
  results; other files are kept).
- :func:`write_bytes` (and :func:`write_text`, :func:`write_json`) write through a temporary
  file and a rename: a reader sees the old file or the new one, never a torn one.
- :mod:`tmr_cosim.writers`' ``CsvWriter`` writes whole rows, in chunks; if the disk fills up
  it cuts the file back to the last whole row and raises ``DiskFull``, which says how far the
  file goes.
"""
from __future__ import annotations

import errno
import json
import os
import threading
import time
from pathlib import Path

from .paper_model import COMPARE_FIGURES, FIGURES

LOCK = ".tmr-cosim.lock"
#: the files this tool writes into an output folder
OWN_FILES = ("results.csv", "run.json", "scenario.toml", "indices.txt", "animation.gif",
             "report.md", "data.json", "sweep.csv", "sweep.png", "study.txt", "step_study.png")
OWN_FIGURES = FIGURES + COMPARE_FIGURES
#: each command's folder: ``(the files that say a folder is one, the files it replaces with
#: --force, the figure stems it replaces)``; --force replaces the folder's own command's files
#: only, and a folder of another command is refused
KINDS = {
    "run": (("results.csv", "run.json"), ("results.csv", "run.json", "scenario.toml",
                                          "animation.gif"), FIGURES),
    "compare": (("indices.txt",), ("indices.txt",), COMPARE_FIGURES),
    "sweep": (("sweep.csv",), (), ()),
    "paper": (("report.md", "data.json"), ("report.md", "data.json"), ()),
    "study": (("study.txt",), ("study.txt", "step_study.png"), ()),
}


def _own_names():
    yield from OWN_FILES
    for stem in OWN_FIGURES:
        for ext in ("png", "pdf"):
            yield f"{stem}.{ext}"
    yield "runs"


class Terminated(KeyboardInterrupt):
    """SIGTERM before a command's own handler: unwound like Ctrl-C, so that the finally blocks
    release the output folder's lock and remove temporary files (Python's default ends the
    process where it stands); said "terminated", exit status 143."""

    word, exit_code = "terminated", 143


def unwind_on_sigterm() -> None:
    """SIGTERM raises :class:`Terminated` in the main thread from now on (the CLI's start;
    a run's and a sweep's own handlers take over while they run, and give it back)."""
    import signal

    def terminated(signum, frame):
        raise Terminated()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, terminated)


class OutputError(RuntimeError):
    """An output folder that cannot be used; the message says why and what to do."""


def _reason(exc: OSError) -> str:
    return {errno.EACCES: "permission denied", errno.EROFS: "read-only file system",
            errno.ENOSPC: "no space left on the device", errno.ENOTDIR: "a part of the path "
            "is a file", errno.ENAMETOOLONG: "the name is too long", errno.EDQUOT:
            "the disk quota is used up", errno.EFBIG: "the file is larger than the limit on "
            "file sizes (ulimit -f)", errno.EEXIST: "there is a file of that name already "
            "(a folder was to be made there)"}.get(
        exc.errno, exc.strerror or str(exc))


#: the errors of writing or reading a file that are the machine's, not a bug: one line each
FILE_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES,
               errno.ENAMETOOLONG, errno.ENOTDIR, errno.EISDIR, errno.EPERM, errno.EEXIST)


def file_error(exc: OSError) -> str:
    """The one line for an OSError of :data:`FILE_ERRORS`: the file, then the reason, then
    what the raiser added to the system's message (e.g. "(unpacking X into the temporary
    folder; TMPDIR chooses another)")."""
    where = f"{exc.filename}: " if exc.filename else ""
    plain = os.strerror(exc.errno) if exc.errno else ""
    added = exc.strerror[len(plain):] if plain and exc.strerror and \
        exc.strerror.startswith(plain) else ""
    return f"{where}{_reason(exc)}{added}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _host() -> str:
    import socket

    return socket.gethostname()


def unfinished(folder) -> str | None:
    """Where ``folder``'s run.json says "running": what that means now (its process alive,
    or gone without finishing: killed, crashed, or its disk filled at the end), for any
    command that reads the folder; None for a finished run or no record."""
    try:
        meta = json.loads((Path(folder) / "run.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("status") != "running":
        return None
    pid = meta.get("pid")
    if not isinstance(pid, int) or meta.get("host") not in (None, _host()):
        return (f"{folder}/run.json says the run is still running (on {meta.get('host')}); "
                "its results may be partial")
    if _alive(pid):
        return (f"the run in {folder} is still running (process {pid}): its results.csv "
                "holds the rows written so far")
    return (f"the run in {folder} did not finish: run.json says \"running\", but its process "
            f"{pid} is gone (killed, crashed, or its disk filled at the end); results.csv "
            "holds the rows it wrote before")


def read_run(arg, max_rows: int | None = None):
    """``(path, rows, note)``: the results file ``arg`` names (a results.csv, or a run's folder
    holding one), its rows (a one-line ValueError where it has a header only) and, where the
    folder's run.json says the run is not done, what that means (:func:`unfinished`; else
    None)."""
    from .results import read_results

    path = Path(arg)
    if path.is_dir():
        if not (path / "results.csv").is_file():
            raise ValueError(f"{path} is a folder without a results.csv")
        path = path / "results.csv"
    res = read_results(path, max_rows=max_rows)
    if len(res) == 0:
        raise ValueError(f"{path}: no rows, only a header (the run recorded nothing)")
    return path, res, unfinished(path.parent)


def _earlier(path: Path, markers) -> str | None:
    """A description of the earlier results in ``path``, or None."""
    for name in markers:
        f = path / name
        if f.exists():
            when = time.strftime("%Y-%m-%d %H:%M", time.localtime(f.stat().st_mtime))
            status = ""
            if name == "run.json":
                try:
                    meta = json.loads(f.read_text())
                    status = meta.get("status", "")
                except (OSError, ValueError, AttributeError):
                    status, meta = "unreadable", {}
                pid = meta.get("pid") if isinstance(meta, dict) else None
                if status == "running" and isinstance(pid, int) and not _alive(pid) and \
                        meta.get("host") in (None, _host()):
                    status = (f"running, but its process {pid} is gone: it died (killed, or "
                              "crashed) after the last rows in results.csv")
            return f"{name} of {when}" + (f", status {status!r}" if status else "")
    return None


#: how a remedy names the output folder and the replacing: the Python API's keywords, unless
#: the command line says it speaks (:func:`speak_as_cli`)
WORDS = {"out": "out=", "force": "force=True", "cli": False}


def speak_as_cli() -> None:
    """Remedies name the CLI's options (``--out``, ``--force``), and problems the command line
    (:func:`tmr_cosim.api.said`), from now on in this process."""
    WORDS.update(out="--out", force="--force", cli=True)


def another_out() -> str:
    return f"choose another {WORDS['out']}"


def add_force() -> str:
    return f"add {WORDS['force']}"


#: one thread of this process claims or releases a folder at a time
_CLAIMING = threading.Lock()


class RunFolder:
    """One claimed output folder; use as a context manager or call :meth:`release`."""

    def __init__(self, path, force: bool = False, markers=("run.json", "results.csv"),
                 links: bool | None = None, kind: str = "run"):
        """``links``: whether symbolic links at this tool's file names may be removed (default:
        with ``force``); else they are refused.  ``kind``: the command whose folder it is
        (:data:`KINDS`)."""
        self.path = Path(path)
        self.kind = kind
        self.force = force
        self.links = force if links is None else links
        self.markers = markers
        self._lock = self._lock_fd = None

    def claim(self) -> "RunFolder":
        path = self.path
        if path.is_symlink() and not path.exists():
            raise OutputError(f"the output folder {path} is a symbolic link to "
                              f"{os.readlink(path)}, which does not exist; {another_out()}")
        if path.exists() and not path.is_dir():
            raise OutputError(f"the output folder {path} is a file; {another_out()}")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the output folder {path}: {_reason(exc)}") \
                from None
        self._take_lock()
        try:
            self._no_links()
            self._not_anothers()
            earlier = _earlier(path, self.markers)
            if earlier and not self.force:
                raise OutputError(f"{path} holds an earlier run's results ({earlier}); "
                                  f"{another_out()}, or {add_force()} to replace them")
            if earlier:
                self._remove_own_files()
        except BaseException:
            self.release()
            raise
        return self

    def _take_lock(self):
        with _CLAIMING:  # one thread of this process at a time
            self._take_lock_file()

    def _take_lock_file(self):
        """The lock file ``flock``ed, held open while the run has the folder: the kernel gives
        an flock to one open file and drops it when its process dies, so of several runs on a
        dead run's lock one wins (a pid read and rewritten let two of four win).  The file
        names the holder's pid, for the message; one unlinked between open and flock: again."""
        import fcntl

        lock = self.path / LOCK
        for _ in range(3):
            try:
                fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
            except OSError as exc:
                raise OutputError(f"cannot write into the output folder {self.path}: "
                                  f"{_reason(exc)}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                self._in_use(lock)
                continue  # the holder released it meanwhile
            try:
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except OSError:
                same = False
            if not same:  # released and unlinked after our open: not the lock any longer
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self._lock, self._lock_fd = lock, fd
            return
        raise OutputError(f"cannot take the lock {lock}")

    def _in_use(self, lock):
        """The refusal of a folder whose lock another open file holds."""
        try:
            pid = int(lock.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            return  # released meanwhile (or not yet written): try again
        if pid == os.getpid():
            raise OutputError(f"{self.path} is in use by another run of this process "
                              f"(another thread's); wait for it, or {another_out()}") from None
        raise OutputError(f"{self.path} is in use by another run (process {pid}); wait for "
                          f"it, or {another_out()}") from None

    def _no_links(self):
        """A symbolic link at a name this tool writes would send the results elsewhere:
        refused, or removed (the link, not what it points to) with ``force``."""
        links = [self.path / n for n in _own_names() if (self.path / n).is_symlink()]
        if links and not self.links:
            first = links[0]
            raise OutputError(f"{first} is a symbolic link (to {os.readlink(first)}); this "
                              "tool writes only into its output folder: remove the link"
                              + (f" and {len(links) - 1} more" if len(links) > 1 else "")
                              + f", or {add_force()}, which removes the links")
        for link in links:
            link.unlink()

    def _not_anothers(self):
        """A folder that holds another command's results (a sweep's sweep.csv, a report's
        report.md, ...) is refused, with --force too: those files are not this run's to
        replace."""
        for kind, (signature, _, _) in KINDS.items():
            there = [n for n in signature if (self.path / n).exists()]
            if kind != self.kind and there and not set(there) & set(KINDS[self.kind][0]):
                raise OutputError(f"{self.path} holds the results of another command ("
                                  f"{there[0]}: a {kind}'s); a {self.kind} does not replace "
                                  f"them, with {WORDS['force']} neither: {another_out()}")

    def _remove_own_files(self):
        _, files, stems = KINDS[self.kind]
        for name in files:
            (self.path / name).unlink(missing_ok=True)
        for stem in stems:
            for ext in ("png", "pdf"):
                (self.path / f"{stem}.{ext}").unlink(missing_ok=True)

    def release(self):
        if self._lock is not None:
            with _CLAIMING:
                self._lock.unlink(missing_ok=True)  # then closed: its flock goes with it
                os.close(self._lock_fd)
                self._lock = self._lock_fd = None

    def __enter__(self):
        return self.claim()

    def __exit__(self, *exc):
        self.release()


def write_bytes(path, data: bytes, replace: bool = True) -> None:
    """``data`` at ``path``, atomically: a temporary file beside it, then a rename, so that a
    reader (or a second process writing the same file) sees the old file or the new one, never a
    torn one.  ``replace=False``: a link instead of the rename, which raises FileExistsError
    where a file appeared at ``path`` meanwhile (never over it)."""
    from .locking import temporary_name

    path = Path(path)
    tmp = temporary_name(path)
    try:
        tmp.unlink(missing_ok=True)  # a link planted at the temporary name is not followed
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        (os.replace if replace else os.link)(tmp, path)
    except OSError as exc:  # named by the file it was to be (a write error names none)
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path, text: str) -> None:
    """``text`` at ``path``, atomically."""
    write_bytes(path, text.encode())


def write_json(path, data) -> None:
    """``data`` as JSON at ``path``, atomically."""
    write_text(path, json.dumps(data, indent=2, default=float) + "\n")


def private_dir(path) -> Path:
    """A cache folder that only this user can write (:func:`tmr_cosim.private.private_dir`);
    :class:`OutputError` where it cannot be made or is not private."""
    from .private import private_dir as make

    try:
        return make(path)
    except OSError as exc:
        raise OutputError(str(exc) if not exc.errno else
                          f"cannot create the cache folder {path}: {_reason(exc)}") from None


def cached_blob(folder, data: bytes, suffix: str = ".fmu") -> Path:
    """``data`` in the content-addressed cache ``folder`` (see :func:`private_dir`), as
    ``<sha256><suffix>``; an entry that is there is used only if its bytes have that hash (a
    truncated or replaced entry is written again)."""
    import hashlib

    folder = private_dir(folder)
    digest = hashlib.sha256(data).hexdigest()
    target = folder / f"{digest}{suffix}"
    try:
        if not target.is_symlink() and target.is_file() and \
                hashlib.sha256(target.read_bytes()).hexdigest() == digest:
            return target
    except OSError:
        pass
    if target.is_symlink():
        target.unlink()
    write_bytes(target, data)
    return target

