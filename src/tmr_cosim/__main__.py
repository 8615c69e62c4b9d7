"""``python -m tmr_cosim``: the same as the ``tmr-cosim`` command."""
from .cli import entry_point

entry_point()
