#!/usr/bin/env python3
"""The hardening rounds' reproducers (issues 22 and 30), run again as a user would, each one
classified: ``crash`` (killed by a signal it was not sent), ``hang`` (past its time limit),
``traceback`` (a Python traceback or "internal error" on stderr), ``leak`` (a leaked
resource reported), ``lost`` (a file that was
there before is gone or changed), ``wrong`` (an outcome other than the documented one) or
``ok`` (a one-line error, a refusal or a correct result, as the issue asks).  An error is
one line "error: ...", or a scenario's list of problems ("error: 2 problems in the
scenario:", one line each).

    python tests/probes.py [-k SUBSTRING] [--list]

Not part of the test suite (each fix has its own test there, which failed before the fix):
this is the issue's own check, in its words, that nothing of the rounds has come back.  It
runs in a temporary folder with a temporary TMR_CACHE_DIR and the checkout's FMUs; the
full-disk probes need root (a small tmpfs), the sleeping observer a C compiler.  Exit status
1 if any probe is not ``ok``.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
CRASHES = {signal.SIGSEGV, signal.SIGBUS, signal.SIGABRT, signal.SIGILL, signal.SIGFPE}


@dataclass
class Probe:
    name: str
    item: str                    # "30.2": issue 30, item 2
    cmd: str                     # bash; $T the probe's folder, $SLEEPER, $ROOT, $PAPER
    setup: str = ""              # bash that must succeed first
    expect: str = "error"        # "error" (exit 1, one line "error: ..."), "done" (exit 0),
    #                              "either" of those, "signal" (exit 128 + the signal sent),
    #                              "stopped" (any exit but 0, no traceback)
    needle: str = ""             # what the one line (or the output for "done") must say
    absent: str = ""             # what stderr must not say ("leaked": the class is leak)
    timeout: float = 120.0
    send: tuple = ()             # (signal, seconds after start, to the process group?)
    check: str = ""              # bash run after: exit 0 if nothing was lost or wrong
    check_class: str = "lost"    # the class when check fails


def _probes() -> list[Probe]:
    from probes_list import PROBES  # the list, beside this file

    return PROBES


def _classify(p: Probe, rc, out: str, err: str, sent) -> tuple[str, str]:
    last = (err.strip().splitlines() or [""])[-1][:160]
    if rc is None:
        return "hang", f"still running after {p.timeout:.0f} s"
    sig = -rc if rc < 0 else (rc - 128 if rc > 128 else 0)
    if sig in CRASHES and sig != sent:
        return "crash", f"killed by {signal.Signals(sig).name}"
    if "Traceback (most recent call last)" in err or "internal error" in err:
        return "traceback", last
    if p.absent and p.absent in err:
        return ("leak" if p.absent == "leaked" else "wrong"), f"{p.absent!r} in {last!r}"
    if p.expect == "signal" or p.expect == "stopped":
        if p.expect == "signal" and rc != 128 + sent:
            return "wrong", f"exit {rc}, not 128 + {sent}: {last}"
        return ("ok", f"exit {rc}: {last}") if rc != 0 else ("wrong", "exit 0")
    if p.expect == "either" and rc == 0:
        return "ok", (out.strip().splitlines() or ["done"])[-1][:160]
    if p.expect in ("error", "either"):  # progress lines on stderr are not the error
        lines = [ln for ln in err.strip().splitlines() if not ln.startswith("progress: ")]
        if rc == 0:
            return "wrong", f"exit 0 where a refusal was expected; stdout {out.strip()[-120:]!r}"
        if sent and rc == 128 + sent:  # ended by the signal it was sent: the line is a notice
            lines = [ln for ln in lines if ln.startswith("error:")] or lines
        if rc != 1 or not lines or not lines[0].startswith("error:") or p.needle not in err \
                or (len(lines) > 1 and " problem" not in lines[0]):
            return "wrong", f"exit {rc}, stderr {err.strip()[-200:]!r}"
        return "ok", " ".join(ln.strip() for ln in lines)[:160]
    if rc != 0:
        return "wrong", f"exit {rc}: {last}"
    if p.needle and p.needle not in out + err:
        return "wrong", f"{p.needle!r} not in the output: {out.strip()[-160:]!r}"
    return "ok", (out.strip().splitlines() or ["done"])[-1][:160]


def _run(p: Probe, env: dict, folder: Path) -> tuple[str, str, float]:
    folder.mkdir(parents=True)
    env = dict(env, T=str(folder))
    if p.setup:
        s = subprocess.run(["bash", "-c", p.setup], cwd=folder, env=env, capture_output=True,
                           text=True, timeout=600)
        if s.returncode != 0:
            return "setup", f"the setup failed: {(s.stderr or s.stdout).strip()[-200:]}", 0.0
    t0 = time.monotonic()
    proc = subprocess.Popen(["bash", "-c", p.cmd], cwd=folder, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    sent = 0
    if p.send:
        sig, after, group = p.send
        try:
            proc.communicate(timeout=after)
        except subprocess.TimeoutExpired:
            (os.killpg if group else os.kill)(proc.pid, sig)
            sent = sig
    try:
        out, err = proc.communicate(timeout=p.timeout)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        rc = None
    took = time.monotonic() - t0
    cls, detail = _classify(p, rc, out or "", err or "", sent)
    if cls == "ok" and p.check:
        c = subprocess.run(["bash", "-c", p.check], cwd=folder, env=env, capture_output=True,
                           text=True, timeout=600)
        if c.returncode != 0:
            cls, detail = p.check_class, (c.stdout + c.stderr).strip()[-200:] or "check failed"
    return cls, detail, took


def _sleeper(tmp: Path) -> str:
    sys.path.insert(0, str(ROOT / "tests"))
    from cfmus import c_observer, compiler

    if not compiler():
        return ""
    fmu = c_observer(tmp / "sleeper", defines=("SLEEP_AFTER=50",))
    return str(fmu.rename(fmu.with_name("CObs_sleep.fmu")))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", default="", help="only the probes whose name or item has this")
    ap.add_argument("--list", action="store_true", help="list the probes, run none")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).parent))
    probes = [p for p in _probes() if args.k in p.name or args.k == p.item]
    if args.list:
        for p in probes:
            print(f"{p.item:6} {p.name}")
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="tmr_probes_"))
    (tmp / "sleeper").mkdir()
    env = dict(os.environ, TMR_CACHE_DIR=str(tmp / "cache"), ROOT=str(ROOT),
               PAPER=str(PAPER), SLEEPER=_sleeper(tmp), PYTHON=sys.executable,
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    counts: dict[str, int] = {}
    try:
        for i, p in enumerate(probes):
            cls, detail, took = _run(p, env, tmp / f"p{i:03d}")
            counts[cls] = counts.get(cls, 0) + 1
            print(f"{cls:9} {p.item:6} {p.name:52.52} {took:6.1f} s  {detail}", flush=True)
    finally:
        subprocess.run(f"umount {tmp}/p*/M 2>/dev/null", shell=True)
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"# {len(probes)} probes, {time.strftime('%Y-%m-%d')}: " +
          ", ".join(f"{n} {c}" for c, n in sorted(counts.items())))
    return 0 if set(counts) <= {"ok"} else 1


if __name__ == "__main__":
    sys.exit(main())
