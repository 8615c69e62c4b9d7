"""What is wrong with a scenario: one :class:`Problem` per thing, all of them in one
:class:`ScenarioError`."""
from __future__ import annotations

from dataclasses import dataclass

#: the "file" of a problem caused by --set or --swap
COMMAND_LINE = "command line"


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a scenario; ``where`` is ``block``, ``block.port`` or a section."""

    file: str
    where: str
    message: str
    warning: bool = False

    def __str__(self):
        kind = "warning" if self.warning else "error"
        return f"{self.file}: {self.where}: {kind}: {self.message}"


class ScenarioError(ValueError):
    """A scenario that cannot run; ``problems`` lists every error found (and the warnings)."""

    #: the most problems the message lists (all are in ``problems``)
    SHOWN = 25

    def __init__(self, problems, what: str = "the scenario"):
        self.problems = list(problems)
        errors = [p for p in self.problems if not p.warning]
        head = f"{len(errors)} problem{'s' if len(errors) != 1 else ''} in {what}"
        # the errors only: warnings about what follows from them (an input left unconnected
        # because its source failed) would bury them
        shown = errors or self.problems
        lines = [str(p) for p in shown[:self.SHOWN]]
        if len(shown) > self.SHOWN:
            lines.append(f"... and {len(shown) - self.SHOWN} more")
        super().__init__(head + ":\n  " + "\n  ".join(lines))


