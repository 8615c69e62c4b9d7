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


#: the exceptions the signals raised while the command still imports (empty: none came)
_SIGNALLED = []


def _terminated(signum, frame):
    _SIGNALLED.append(EarlyTermination())
    raise _SIGNALLED[-1]


def _interrupted(signum, frame):
    _SIGNALLED.append(KeyboardInterrupt())
    raise _SIGNALLED[-1]


def main():
    """Handle the signals, then import and run the command; exit with its status."""
    interrupt = None
    try:
        signal.signal(signal.SIGTERM, _terminated)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not ignored
            interrupt = signal.signal(signal.SIGINT, _interrupted)
    except ValueError:  # not the main thread (an embedding host): its own handlers stand
        pass
    try:
        from tmr_cosim.cli import entry_point
    except BaseException:
        # a signal while importing, whatever the import made of it (Python 3.11 wraps it in a
        # RuntimeError inside a dataclass's __set_name__; numpy's C import replaces it with an
        # ImportError about "datetime"): the signal's word and status
        if not _SIGNALLED:
            raise
        print(getattr(_SIGNALLED[0], "word", "interrupted"), file=sys.stderr)
        sys.exit(getattr(_SIGNALLED[0], "exit_code", 130))
    if interrupt is not None:  # Ctrl-C as Python answers it, for the command's own handling
        signal.signal(signal.SIGINT, interrupt)
    entry_point()


if __name__ == "__main__":
    main()
