"""The one exception type that the CLI turns into a one-line message and a non-zero exit, and its warning."""

from __future__ import annotations

import warnings


class ShapoError(Exception):
    """A user-facing error: bad input, a missing file, an impossible request.

    The message names the file or value and says what is wrong; the CLI prints it on one line.
    """


class ShapoWarning(UserWarning):
    """Input that is read but probably gives bad results (e.g. depth quantised in whole metres)."""


def warn(message: str) -> None:
    """Emit a ShapoWarning; it prints as one line ``warning: MESSAGE`` (in worker processes too)."""
    warnings.warn(message, ShapoWarning, stacklevel=2)


_format_warning = warnings.formatwarning


def _one_line(message, category, filename, lineno, line=None) -> str:  # noqa: ANN001
    if isinstance(category, type) and issubclass(category, ShapoWarning):
        return f"warning: {message}\n"
    return _format_warning(message, category, filename, lineno, line)


warnings.formatwarning = _one_line
