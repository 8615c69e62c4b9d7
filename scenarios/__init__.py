"""The built-in scenarios (installed as the package data ``tmr_cosim.scenarios``):
``tmr-cosim scenarios`` lists them, ``tmr-cosim run paper`` runs one by name, and
``tmr-cosim init DIR`` copies them into a folder to edit."""
