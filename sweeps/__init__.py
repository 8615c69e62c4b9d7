"""The built-in sweep files (installed as the package data ``tmr_cosim.sweeps``):
``tmr-cosim sweep observers`` runs one by name; ``tmr-cosim init DIR`` copies them."""
