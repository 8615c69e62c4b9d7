"""``python -m tmr_cosim``: the same as the ``tmr-cosim`` command."""
from tmr_cosim_launch import main

main()
