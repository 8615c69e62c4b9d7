"""Commands started as a user starts them, and waited for by state, not by time (a test must
pass on a busy machine): the console script's launcher (``python -m tmr_cosim_launch``, what
``tmr-cosim`` runs), and the moment its signal handling is in place."""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def caught(pid: int) -> int:
    """The signals process ``pid`` catches (/proc/PID/status SigCgt), as a bit mask."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return int(line.split()[1], 16)
    except OSError:
        pass
    return 0


def launched(*args, **popen) -> subprocess.Popen:
    """``tmr-cosim ARGS`` as the console script starts it, returned once its launcher has
    taken SIGTERM (from then on a signal is answered in its words, whatever the load)."""
    import signal

    popen.setdefault("cwd", ROOT)
    popen.setdefault("stdout", subprocess.PIPE)
    popen.setdefault("stderr", subprocess.PIPE)
    popen.setdefault("text", True)
    proc = subprocess.Popen([sys.executable, "-m", "tmr_cosim_launch", *map(str, args)],
                            **popen)
    while not caught(proc.pid) & (1 << (signal.SIGTERM - 1)) and proc.poll() is None:
        time.sleep(0.001)
    return proc


def wait_for(path: Path, proc, limit: float = 600.0) -> None:
    """Until ``path`` exists (a state the command or its FMU makes), ``proc`` still alive."""
    t0 = time.monotonic()
    while not Path(path).exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < limit, f"{path} never appeared"
        time.sleep(0.01)
