"""The block FMUs' slave scripts, one per FMU, named like it (installed as the package data
``tmr_cosim.blocks``; never imported into a master's process: :mod:`tmr_cosim.build` packages
each script into its FMU)."""

#: every block of the paper's loop, in the order the docs list them, then the track motors
#: (beyond the paper: docs/actuators.md)
BLOCKS = ("TrackedRobot", "FTESO", "LESO", "FESO", "KinematicController", "FXZNN",
          "FigureEight", "Disturbance", "Noise", "TrackMotors")
