"""The project's error root, defined in ``robots`` (the lowest package) so that the robot models raise
mcsip's errors without importing ``pipeline``.

:class:`McsipError` is the root of every error a user can cause; the CLI prints its message on one line and
exits with its ``exit_code``. :mod:`pipeline.errors` imports these names and defines the rest of the hierarchy
(with the exit codes); code outside ``robots`` imports them from there.
"""

from __future__ import annotations


class McsipError(Exception):
    """Root of every error mcsip raises on purpose. ``exit_code`` is what the CLI returns."""

    exit_code = 2


class ModelError(McsipError):
    """A robot model or its parameter file is invalid, or a name is unknown to it."""


def unknown_name_message(kind: str, name: str, valid) -> str:
    """Return "unknown <kind> 'name'; valid: a, b, c" with the valid names sorted."""
    names = sorted(str(v) for v in valid)
    shown = ", ".join(names) if len(names) <= 80 else ", ".join(names[:80]) + f", ... ({len(names)} in all)"
    return f"unknown {kind} {name!r}; valid: {shown}"
