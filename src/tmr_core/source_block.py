"""Shared FMU adapter of the blocks without inputs (FigureEight, Disturbance, Noise).

A source's outputs after ``doStep(t, h)`` are its signal at ``t + h``; in Initialization Mode
they are the signal at the start time given to ``fmi2SetupExperiment``.
"""
from __future__ import annotations

from .slave import BlockSlave


class SourceSlave(BlockSlave):
    """Base of the source slaves: subclasses implement ``signal(t)``, writing the outputs."""

    def signal(self, t: float) -> None:
        raise NotImplementedError

    def advance(self, t, h):
        self.time = t + h

    def compute_outputs(self):
        self.signal(self.time)

