"""Private cache folders: where compiled code and cached FMUs are kept that this tool later
loads or trusts, so only this user may write there."""
from __future__ import annotations

import os
import stat
from pathlib import Path


def private_dir(path) -> Path:
    """A cache folder that only this user can write: made with mode 0700; an existing one that
    is a link, someone else's, or writable by others is refused with an ``OSError`` (errno
    None) that says so, since what is in it would be trusted (compiled code is loaded from
    there)."""
    path = Path(path)
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = os.lstat(path)
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise OSError(f"the cache folder {path} is not a folder of its own (a link or a "
                      "file); remove it")
    if not _only_mine(st):
        raise OSError(f"the cache folder {path} belongs to another user or others may write "
                      "into it; remove it, or set TMR_CACHE_DIR to a folder of yours")
    return path


def is_private(path) -> bool:
    """Whether the folder at ``path`` (where a link leads, if it is one) exists and only this
    user can write into it: the test :func:`private_dir` makes, for a folder that is only
    looked into."""
    try:
        st = os.stat(path)
    except OSError:
        return False
    return stat.S_ISDIR(st.st_mode) and _only_mine(st)


def _only_mine(st: os.stat_result) -> bool:
    return st.st_uid == os.getuid() and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
