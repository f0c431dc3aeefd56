"""The one progress/warning policy of the command line.

A :class:`Reporter` is what a command hands to the library as its ``progress`` callable:

- ``progress(msg)`` (or calling the reporter) prints ``  ... msg`` on stderr, unless quiet
  (``--quiet``, or ``--json`` where stdout is the result and progress would only be noise);
- ``warning(msg)`` prints ``warning: msg`` on stderr *always* (``--quiet`` silences progress,
  never a warning) and keeps it in :attr:`Reporter.warnings`, for the command's JSON or report.

Library code that may warn asks its ``progress`` callable for a ``warning`` method
(:func:`warn`), so a plain callable (a test's ``list.append``) still receives the message,
prefixed ``WARNING:`` as before. It lives in ``models`` so that ``identify``'s CLI helpers may
use it (no subpackage imports the ``commands`` glue).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

__all__ = ["Reporter", "warn"]


class Reporter:
    """Progress lines (suppressible) and warnings (always shown, collected) on stderr.

    Parameters
    ----------
    quiet
        Suppress the progress lines (not the warnings).
    prefix
        Printed before each progress line.

    Attributes
    ----------
    warnings
        Every warning given, in order, without the ``warning:`` prefix.
    """

    def __init__(self, quiet: bool = False, *, prefix: str = "  ... ") -> None:
        self.quiet = bool(quiet)
        self.prefix = prefix
        self.warnings: list[str] = []

    def progress(self, msg: str) -> None:
        """Print a progress line on stderr, unless quiet."""
        if not self.quiet:
            print(f"{self.prefix}{msg}", file=sys.stderr, flush=True)

    __call__ = progress  # a Reporter is a ``progress`` callable for the library

    def warning(self, msg: str) -> None:
        """Print ``warning: msg`` on stderr (even when quiet) and keep it."""
        self.warnings.append(msg)
        print(f"warning: {msg}", file=sys.stderr, flush=True)


def warn(progress: Callable[[str], None] | None, msg: str) -> None:
    """Give the warning ``msg`` through a library function's ``progress`` argument.

    Parameters
    ----------
    progress
        A :class:`Reporter` (its :meth:`~Reporter.warning` is called), another callable (called
        with ``"WARNING: " + msg``), or None (nothing).
    msg
        The warning, without a prefix.
    """
    if progress is None:
        return
    w = getattr(progress, "warning", None)
    if callable(w):
        w(msg)
    else:
        progress(f"WARNING: {msg}")
