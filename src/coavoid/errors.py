"""Exceptions of coavoid.

Everything coavoid raises on purpose derives from :class:`CoavoidError`.  Errors
about user input (a scenario file, a command-line argument) derive from
:class:`InputError`; the command line turns them into a one-line message on
stderr and exit status 2.
"""

from __future__ import annotations


class CoavoidError(Exception):
    """Base class of every error raised by coavoid on purpose."""


class InputError(CoavoidError):
    """Input that coavoid refuses (exit status 2 on the command line)."""


class ScenarioError(InputError):
    """A scenario file that does not validate.

    ``field`` is the dotted path of the offending key (``controller.kv``,
    ``arms[1].q0``) or ``None`` for a whole-file problem.
    """

    def __init__(self, message: str, *, field: str | None = None) -> None:
        self.field = field
        self.reason = message
        super().__init__(f"{field}: {message}" if field else message)


class UnsafeStateError(ScenarioError):
    """A start or goal configuration lies inside a collision set (phi <= r)."""

    def __init__(self, message: str, *, field: str | None, pair: str, distance: float) -> None:
        self.pair = pair
        self.distance = distance
        super().__init__(message, field=field)
