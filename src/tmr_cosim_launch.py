"""The ``tmr-cosim`` command's first lines (its console script calls :func:`main`).

Ctrl-C and SIGTERM are answered from here on, before anything heavy is imported: importing
the package (its compiled math core is looked up, Cython's version read) and the command's
modules takes a good part of a second, seconds on a busy machine, and a signal then gave a
``KeyboardInterrupt`` traceback (or, for SIGTERM, the bare default: killed, status -15).  Now
it is ``interrupted`` and status 130 for SIGINT, ``terminated`` and 143 for SIGTERM, at any
moment.  This module is outside the package on purpose: importing ``tmr_cosim`` runs its
``__init__`` first, which would open the window again.
"""
import signal
import sys


class EarlyTermination(KeyboardInterrupt):
    """SIGTERM before the command's own handler takes over (:mod:`tmr_cosim.outdir`'s
    ``Terminated``, of which this is the early twin)."""

    word, exit_code = "terminated", 143


def _terminated(signum, frame):
    raise EarlyTermination()


def main():
    """Handle the signals, then import and run the command; exit with its status."""
    try:
        signal.signal(signal.SIGTERM, _terminated)
    except ValueError:  # not the main thread (an embedding host): its own handlers stand
        pass
    try:
        from tmr_cosim.cli import entry_point
    except (KeyboardInterrupt, RuntimeError) as exc:  # SIGINT or SIGTERM while importing;
        # inside a class body's __set_name__ (a dataclass) Python 3.11 wraps it in a RuntimeError
        cause = exc if isinstance(exc, KeyboardInterrupt) else exc.__cause__
        if not isinstance(cause, KeyboardInterrupt):
            raise
        print(getattr(cause, "word", "interrupted"), file=sys.stderr)
        sys.exit(getattr(cause, "exit_code", 130))
    entry_point()


if __name__ == "__main__":
    main()
