"""Exceptions of coavoid.

Everything coavoid raises on purpose derives from :class:`CoavoidError`.  Errors
about user input (a scenario file, a command-line argument) derive from
:class:`InputError`; the command line turns them into a one-line message on
stderr and exit status 2.
"""

from __future__ import annotations


class CoavoidError(Exception):
    """Base class of every error raised by coavoid on purpose.

    Anything else that escapes coavoid (a ``ValueError`` from numpy, a ``KeyError``) is
    a bug, not a refusal.
    """


class InputError(CoavoidError):
    """Input that coavoid refuses (exit status 2 on the command line).

    Raised for a wrong argument of a library function (a shape, a non-finite value, an
    unknown name) as well as for a bad scenario file (:class:`ScenarioError`).  The
    message is one line, meant for the user (see ``docs/formats.md``, exit status).
    """


class ScenarioError(InputError):
    """A scenario file that does not validate (see ``docs/scenarios.md``).

    The message reads ``"<field>: <reason>"``, or just the reason without a field.

    Attributes:
        field: The dotted path of the offending key (``controller.kv``,
            ``arms[1].q0``) or ``None`` for a whole-file problem.
        reason: The message without the field path.
    """

    def __init__(self, message: str, *, field: str | None = None) -> None:
        """Create the error.

        Args:
            message: Why the value is refused (without the field path).
            field: The dotted path of the offending key (``controller.kv``,
                ``arms[1].q0``), or ``None`` for a whole-file problem.
        """
        self.field = field
        self.reason = message
        super().__init__(f"{field}: {message}" if field else message)


class UnsafeStateError(ScenarioError):
    """A start or goal configuration lies inside a collision set (``phi <= r``).

    Attributes:
        pair: The name of the pair that is in collision.
        distance: That pair's distance ``phi`` [m] at the configuration.
    """

    def __init__(self, message: str, *, field: str | None, pair: str, distance: float) -> None:
        """Create the error.

        Args:
            message: Why the configuration is refused (without the field path).
            field: The dotted path of the offending key (``arms[0].q0``,
                ``arms[1].q_goal``), or ``None``.
            pair: The name of the pair that is in collision.
            distance: That pair's distance ``phi`` [m] at the configuration.
        """
        self.pair = pair
        self.distance = distance
        super().__init__(message, field=field)


class CollisionSetError(InputError):
    """A state inside a pair's collision set (``phi <= r``), refused by a control step.

    :meth:`~coavoid.control.loop.StepLoop.step` of every controller raises it before
    evaluating the law: inside the collision set the closed-form law is undefined (its
    barrier is infinite at ``phi = r``; the torque would be ``inf`` and ``Vdot`` NaN), and
    the optimisation-based kinds have no admissible barrier there.  The simulator does not
    raise it: a run that reaches ``phi <= r`` ends with status ``collision``.

    Attributes:
        pair: The name of the pair deepest inside its collision set.
        pair_index: Its index among the cell's pairs.
        distance: Its distance ``phi`` [m].
        r: Its collision radius [m].
    """

    def __init__(self, message: str, *, pair: str, pair_index: int, distance: float,
                 r: float) -> None:
        """Create the error.

        Args:
            message: The one-line message.
            pair: The name of the pair deepest inside its collision set.
            pair_index: Its index among the cell's pairs.
            distance: Its distance ``phi`` [m].
            r: Its collision radius [m].
        """
        self.pair = pair
        self.pair_index = pair_index
        self.distance = distance
        self.r = r
        super().__init__(message)


class NonFiniteTorqueError(CoavoidError):
    """A control step computed a torque, or a certificate value, that is not finite.

    :meth:`~coavoid.control.loop.StepLoop.step` of every controller raises it instead of
    returning a NaN or infinite ``tau`` (which a robot must never receive), or a ``V`` /
    ``Vdot`` that is not finite (the step's torque would then be uncertified), e.g. for a
    finite but huge ``q`` whose tracking potential overflows.  The inputs were finite and
    outside every collision set (those are refused first, with :class:`InputError` and
    :class:`CollisionSetError`).

    Attributes:
        kind: The controller kind.
        quantity: What is not finite: ``"tau"``, ``"V"``, ``"Vdot"`` or ``"phi"`` (the
            pair distances at the state).
    """

    def __init__(self, message: str, *, kind: str, quantity: str) -> None:
        """Create the error.

        Args:
            message: The one-line message.
            kind: The controller kind.
            quantity: What is not finite (``"tau"``, ``"V"``, ``"Vdot"`` or ``"phi"``).
        """
        self.kind = kind
        self.quantity = quantity
        super().__init__(message)
