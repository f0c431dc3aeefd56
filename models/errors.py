"""Errors for bad user input, shared by every subpackage.

Anything the user can fix (a malformed parameter file, a bad CSV column, a log too short to
identify from) raises an :class:`InputError` that names where the problem is and what to do.
The CLI turns these into a one-paragraph message and exit code 2; programming errors stay
ordinary exceptions with tracebacks.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class InputError(Exception):
    """A problem with user-supplied input, located as precisely as possible.

    Parameters
    ----------
    message
        What is wrong, in the user's terms.
    path
        The file concerned, if any.
    line, column
        1-based position in that file, if known. ``column`` may be a column name.
    field
        The parameter or signal name concerned, if any (for example ``joint_L.J_m``).
    hint
        What to do about it.
    """

    message: str
    path: str | Path | None = None
    line: int | None = None
    column: int | str | None = None
    field: str | None = None
    hint: str | None = None

    def __post_init__(self) -> None:
        super().__init__(str(self))

    def location(self) -> str:
        """Return ``file:line: column C: field F`` with the parts that are known."""
        parts = []
        if self.path is not None:
            loc = str(self.path)
            if self.line is not None:
                loc += f":{self.line}"
            parts.append(loc)
        elif self.line is not None:
            parts.append(f"line {self.line}")
        if self.column is not None:
            parts.append(f"column {self.column}")
        if self.field is not None:
            parts.append(f"field '{self.field}'")
        return ", ".join(parts)

    def __str__(self) -> str:
        loc = self.location()
        text = f"{loc}: {self.message}" if loc else self.message
        if self.hint:
            text += f" ({self.hint})"
        return text


class ParameterError(InputError):
    """A parameter value or parameter file that cannot be used."""
