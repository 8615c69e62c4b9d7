#!/usr/bin/env python3
"""Build every block FMU into fmus/ (or only the named ones): ``python build_fmus.py [BLOCK ...]``.

The same as ``tmr-cosim build``; see :mod:`tmr_cosim.build`.
"""
import sys
from pathlib import Path

try:
    from tmr_cosim.build import main
except ImportError:  # not installed: run from the checkout
    sys.path.insert(0, str(Path(__file__).resolve().parent / "src"))
    from tmr_cosim.build import main

if __name__ == "__main__":
    sys.exit(main())
