"""The value checkers of the scenario format.

They are shared by every file format that reads like a scenario (scenarios, campaigns;
see ``docs/scenarios.md`` and ``docs/campaigns.md``).

Each checker takes a value and the dotted ``key`` it came from, and returns the value
normalized (a float, a tuple of floats, a string) or raises a
:class:`~coavoid.errors.ScenarioError` whose ``field`` is ``key`` and whose text is one
line that says what is wrong.  :func:`within` prefixes the field of an error raised inside
a nested table, :func:`check_keys` refuses unknown and missing keys.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

from coavoid.errors import ScenarioError

__all__ = [
    "BOUNDS",
    "INF_WORDS",
    "MAX_DEPTH",
    "MAX_LOG_BYTES",
    "MAX_SAMPLES",
    "Bound",
    "arm_index",
    "arm_model",
    "bounded_fields",
    "check_bounds",
    "check_keys",
    "choice",
    "count",
    "describe",
    "factor_or_list",
    "is_list",
    "join_field",
    "too_deep",
    "keys_of",
    "list_of_tables",
    "nonnegative",
    "optional_nonnegative",
    "optional_positive",
    "positive",
    "positive_vector",
    "quoted",
    "quoted_and",
    "real",
    "set_field",
    "string",
    "table",
    "vector",
    "within",
]

INF_WORDS = frozenset({"inf", "+inf", "infinity", "+infinity"})
"""The strings (lower-cased, stripped) read as +inf where a key allows ``inf``."""


@dataclasses.dataclass(frozen=True)
class Bound:
    """The range of sane values of a physical quantity of a scenario.

    A value outside it makes a run meaningless (an arm frozen by 1e300 m/s^2 of gravity,
    a step below a nanosecond, a gain whose torque overflows) and is refused.  An
    infinity that its key allows (``mu_o``, ``torque_limit``, ...) is not checked here.

    Attributes:
        lo: The least value (for an open bound, the least is any value above it).
        hi: The largest value.
        unit: The unit, for the message and docs.
        lo_open: Whether ``lo`` itself is refused (``> lo`` rather than ``>= lo``).
        magnitude: Whether the bound is on ``|value|`` (``-hi <= value <= hi``; ``lo``
            unused).
    """

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    magnitude: bool = False

    def text(self) -> str:
        """Return the range as text: ``"between 1e-07 and 1 s"``, ``"within ±100 rad"``."""
        unit = f" {self.unit}" if self.unit else ""
        if self.magnitude:
            return f"within ±{self.hi:g}{unit}"
        if self.lo_open:
            return f"> {self.lo:g} and <= {self.hi:g}{unit}"
        return f"between {self.lo:g} and {self.hi:g}{unit}"


_GAIN_HI = 1e6
_TORQUE_HI = 1e6  # N m
_TIME_HI = 1e6  # s

BOUNDS: dict[str, Bound] = {
    # timing and integration
    "duration": Bound(0.0, _TIME_HI, "s", lo_open=True),
    "dt": Bound(1e-7, 1.0, "s"),
    "rtol": Bound(1e-13, 0.1),
    "atol": Bound(1e-15, 1.0),
    "wall_time_limit": Bound(0.0, 1e7, "s", lo_open=True),
    "control_period": Bound(0.0, 1.0, "s"),
    "gravity": Bound(0.0, 100.0, "m/s^2", magnitude=True),
    "gravity_3d": Bound(0.0, 100.0, "m/s^2", magnitude=True),
    # [controller] (per-arm overrides of the same name share the bound)
    "kp": Bound(1e-9, _GAIN_HI),
    "mu_o": Bound(1e-9, _GAIN_HI),
    "kv": Bound(1e-9, _GAIN_HI, "N m s/rad"),
    "kv_joints": Bound(1e-9, _GAIN_HI, "N m s/rad"),
    "ka": Bound(1e-9, _GAIN_HI),
    "delta": Bound(1e-9, 1e3, "m/s"),
    "rho": Bound(0.0, _TORQUE_HI, "N m"),
    "rho_eps": Bound(0.0, 1e3, "rad/s"),
    "mu_eps": Bound(0.0, _TORQUE_HI, "N m"),
    "k_eps": Bound(0.0, _TORQUE_HI, "N m"),
    "stall_speed": Bound(1e-9, 1e3, "rad/s"),
    "stall_error": Bound(1e-9, 1e3, "rad"),
    "stall_dwell": Bound(1e-9, _TIME_HI, "s"),
    "stall_filter": Bound(1e-9, _TIME_HI, "s"),
    "eta": Bound(1e-9, 1e9),
    "detour_step": Bound(0.0, 100.0, "rad"),
    "detour_timeout": Bound(1e-9, _TIME_HI, "s"),
    "detour_tol": Bound(1e-9, 100.0, "rad"),
    "mpc_horizon": Bound(1.0, 1e4),
    "mpc_torque_weight": Bound(0.0, _GAIN_HI),
    "mpc_margin": Bound(0.0, 10.0, "m"),
    "cbf_alpha1": Bound(1e-9, _GAIN_HI, "1/s"),
    "cbf_alpha2": Bound(1e-9, _GAIN_HI, "1/s"),
    "cbf_margin": Bound(0.0, 10.0, "m"),
    "torque_limit": Bound(1e-9, 1e9, "N m"),
    "goal_tol": Bound(1e-12, 100.0, "rad"),
    "gravity_observer": Bound(0.0, 0.99),
    # [safety] and [[safety.pairs]]
    "r": Bound(1e-6, 10.0, "m"),
    "R": Bound(1e-6, 100.0, "m"),
    "link_radius": Bound(1e-6, 10.0, "m"),
    "capsule_margin": Bound(0.0, 1.0, "m"),
    # [[arms]] and [[arms.capsules]]
    "links": Bound(1e-3, 100.0, "m"),
    "masses": Bound(1e-3, 1e4, "kg"),
    "com": Bound(0.0, 100.0, "m"),
    "inertias": Bound(1e-12, 1e6, "kg m^2"),
    "base_position": Bound(0.0, 1e3, "m", magnitude=True),
    "base_angle": Bound(0.0, 100.0, "rad", magnitude=True),
    "q0": Bound(0.0, 100.0, "rad", magnitude=True),
    "q_goal": Bound(0.0, 100.0, "rad", magnitude=True),
    "qd0": Bound(0.0, 100.0, "rad/s", magnitude=True),
    "velocity_limit": Bound(1e-9, 1e6, "rad/s"),
    "a": Bound(0.0, 100.0, "m", magnitude=True),
    "b": Bound(0.0, 100.0, "m", magnitude=True),
    "radius": Bound(1e-6, 10.0, "m"),
    # [plant]
    "continue_after_collision": Bound(0.0, _TIME_HI, "s"),
    "mass_factor": Bound(0.01, 100.0),
    "inertia_factor": Bound(0.01, 100.0),
    "disturbance": Bound(0.0, _TORQUE_HI, "N m"),
    "disturbance_tau": Bound(1e-9, _TIME_HI, "s"),
    "disturbance_freq": Bound(1e-9, 1e4, "Hz"),
    "noise_q": Bound(0.0, 10.0, "rad"),
    "noise_qd": Bound(0.0, 100.0, "rad/s"),
    "delay_periods": Bound(0.0, 1e6),
}
"""The sane range of every physical quantity of a scenario, by key (``docs/scenarios.md``).

A key of the same name in several tables (``kp`` of ``[controller]`` and of an arm,
``torque_limit`` of ``[controller]``, an arm and ``[plant]``, ``r`` of ``[safety]`` and
of a pair) has one bound.  ``base`` is checked as ``base_position`` (its x, y, z) and
``base_angle`` (its yaw, or roll, pitch, yaw).  :func:`check_bounds` applies them.
"""

MAX_SAMPLES = 10_000_000
"""The most samples a run may log (``duration / dt``): the log is held in memory."""

MAX_LOG_BYTES = 2 * 1024**3
"""The most memory a run's log may take (its samples times the values logged per sample,
8 bytes each; checked when the scenario is built, which knows the joints and pairs)."""

MAX_DEPTH = 64
"""The deepest nesting of arrays and inline tables in a scenario or campaign file."""


def bounded_fields(cls: type) -> tuple[str, ...]:
    """Return the fields of a spec dataclass that have a :data:`BOUNDS` entry.

    Args:
        cls: The dataclass.

    Returns:
        The field names, in their order (``base`` stands for ``base_position`` and
            ``base_angle``).
    """
    return tuple(f.name for f in dataclasses.fields(cls)
                 if f.name in BOUNDS or f.name == "base")


def check_bounds(obj: object, names: Sequence[str] | None = None) -> None:
    """Refuse a field of ``obj`` outside its :data:`BOUNDS` entry.

    Args:
        obj: A spec dataclass whose fields are already normalized (floats, tuples of
            floats or ``None``).
        names: The fields to check, each a key of :data:`BOUNDS` (``"base"`` is checked
            as ``base_position`` and ``base_angle``); ``None``: every field of ``obj``
            that has one (:func:`bounded_fields`).

    Raises:
        ScenarioError: For the first value outside its range, its ``field`` the field's
            name.
    """
    for name in bounded_fields(type(obj)) if names is None else names:
        value = getattr(obj, name)
        if value is None:
            continue
        values = value if isinstance(value, tuple) else (value,)
        for i, x in enumerate(values):
            key = name
            if name == "base":
                planar = len(values) == 3
                key = "base_angle" if (i == 2 if planar else i >= 3) else "base_position"
            bound = BOUNDS[key]
            _check_bound(x, bound, name, i if isinstance(value, tuple) else None)


def _check_bound(x: float, bound: Bound, field: str, element: int | None) -> None:
    if math.isinf(x):
        return  # allowed by the key's own check (inf for "none")
    if bound.magnitude:
        ok = abs(x) <= bound.hi
    else:
        ok = (x > bound.lo if bound.lo_open else x >= bound.lo) and x <= bound.hi
    # zero is "off" for the keys that take >= 0; a key that needs > 0 has lo > 0
    if ok:
        return
    where = "" if element is None else f"element {element} "
    raise ScenarioError(f"{where}must be {bound.text()} (its sane range), got {x!r}",
                        field=field)


def too_deep(data: object, limit: int = MAX_DEPTH) -> str | None:
    """Return the dotted path of the first value nested deeper than ``limit``, else ``None``.

    Walks iteratively, so any depth is safe (a recursive walk, ``repr`` or ``deepcopy``
    of such data would raise :class:`RecursionError`).

    Args:
        data: Parsed TOML data.
        limit: The deepest nesting allowed (arrays and tables, the top level is 0).

    Returns:
        The path (``"controller.x"``, ``"arms[0].q0"``), or ``None`` when within limit.
    """
    stack: list[tuple[object, str, int]] = [(data, "", 0)]
    while stack:
        value, path, depth = stack.pop()
        if depth > limit:
            return path
        if isinstance(value, Mapping):
            stack.extend((v, join_field(path, k), depth + 1) for k, v in value.items())
        elif is_list(value):
            assert isinstance(value, Sequence)
            stack.extend((v, path, depth + 1) for v in value)
    return None




def set_field(obj: object, name: str, value: object) -> None:
    """Assign to a field of a frozen dataclass during ``__post_init__``.

    Args:
        obj: The dataclass instance.
        name: The field's name.
        value: Its new (normalized) value.
    """
    object.__setattr__(obj, name, value)


def describe(value: object) -> str:
    """Return a short one-line description of a value for an error message.

    Args:
        value: Any value read from a file.

    Returns:
        Its ``repr`` (cut to 40 characters) and its TOML kind, e.g. ``"'x' (a string)"``.
    """
    if isinstance(value, bool):
        return f"{'true' if value else 'false'} (a boolean)"
    kinds: dict[type, str] = {
        str: "a string",
        int: "an integer",
        float: "a number",
        list: "a list",
        tuple: "a list",
        dict: "a table",
    }
    kind = kinds.get(type(value))
    if kind is None:
        kind = "a table" if isinstance(value, Mapping) else f"a {type(value).__name__}"
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{text} ({kind})"


def quoted(values: Sequence[str]) -> str:
    """Return ``values`` quoted and separated by commas: ``'a', 'b', 'c'``.

    Args:
        values: The strings.

    Returns:
        The text for an error message.
    """
    return ", ".join(repr(v) for v in values)


def quoted_and(values: Sequence[str]) -> str:
    """Return ``values`` quoted and joined: ``'a'``, ``'a' and 'b'``, ``'a', 'b' and 'c'``.

    Args:
        values: The strings.

    Returns:
        The text for an error message.
    """
    text = [repr(v) for v in values]
    return " and ".join(text) if len(text) < 3 else ", ".join(text[:-1]) + " and " + text[-1]


def real(value: object, key: str, *, allow_inf: bool = False, element: int | None = None) -> float:
    """Return ``value`` as a finite float (or +inf when ``allow_inf``).

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        allow_inf: Also accept +inf, as a number or one of :data:`INF_WORDS`.
        element: The index of ``value`` in its list, for the message; ``None``: not in a
            list.

    Returns:
        The float.

    Raises:
        ScenarioError: For a bool, a string (other than :data:`INF_WORDS` under
            ``allow_inf``), a non-number, nan, an unrepresentable number, or an
            infinity that is not allowed.
    """
    where = "" if element is None else f"element {element} "
    if allow_inf and isinstance(value, str) and value.strip().lower() in INF_WORDS:
        return math.inf
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ScenarioError(f"{where}must be a number, got {describe(value)}", field=key)
    try:
        x = float(value)
    except (OverflowError, ValueError, TypeError):
        raise ScenarioError(
            f"{where}is not representable as a float: {describe(value)}", field=key
        ) from None
    if math.isnan(x):
        raise ScenarioError(f"{where}must be a number, got nan", field=key)
    if math.isinf(x) and not (allow_inf and x > 0):
        if allow_inf:
            raise ScenarioError(f"{where}must be > 0 (inf for none), got {x!r}", field=key)
        raise ScenarioError(f"{where}must be finite, got {x!r}", field=key)
    return x


def positive(value: object, key: str, *, allow_inf: bool = False) -> float:
    """Return ``value`` as a float > 0.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        allow_inf: Also accept +inf (see :func:`real`).

    Returns:
        The float.

    Raises:
        ScenarioError: If ``value`` is not a number > 0 (see :func:`real`).
    """
    x = real(value, key, allow_inf=allow_inf)
    if not x > 0.0:
        hint = " (inf for none)" if allow_inf else ""
        raise ScenarioError(f"must be > 0{hint}, got {x!r}", field=key)
    return x


def nonnegative(value: object, key: str) -> float:
    """Return ``value`` as a finite float >= 0.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).

    Returns:
        The float.

    Raises:
        ScenarioError: If ``value`` is not a finite number >= 0.
    """
    x = real(value, key)
    if x < 0.0:
        raise ScenarioError(f"must be >= 0, got {x!r}", field=key)
    return x


def optional_positive(value: object, key: str, *, allow_inf: bool = False) -> float | None:
    """Return ``value`` as a float > 0, or ``None`` for ``None``.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        allow_inf: Also accept +inf (see :func:`real`).

    Returns:
        The float, or ``None``.

    Raises:
        ScenarioError: If ``value`` is neither ``None`` nor a number > 0.
    """
    return None if value is None else positive(value, key, allow_inf=allow_inf)


def optional_nonnegative(value: object, key: str) -> float | None:
    """Return ``value`` as a finite float >= 0, or ``None`` for ``None``.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).

    Returns:
        The float, or ``None``.

    Raises:
        ScenarioError: If ``value`` is neither ``None`` nor a finite number >= 0.
    """
    return None if value is None else nonnegative(value, key)


def is_list(value: object) -> bool:
    """Return whether ``value`` is a TOML array (a sequence, not a string or bytes).

    Args:
        value: Any value.

    Returns:
        True for a list or tuple.
    """
    return isinstance(value, Sequence) and not isinstance(value, str | bytes | bytearray)


def vector(
    value: object,
    key: str,
    *,
    length: int | None = None,
    why: str = "",
    min_length: int = 0,
) -> tuple[float, ...]:
    """Return ``value`` as a tuple of finite floats, optionally of a given length.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        length: The exact number of values; ``None``: any.
        why: Why that length, for the message (e.g. ``"one per joint"``).
        min_length: The least number of values.

    Returns:
        The floats.

    Raises:
        ScenarioError: If ``value`` is not a list, has the wrong length, or an element
            is not a finite number.
    """
    if not is_list(value):
        raise ScenarioError(f"must be a list of numbers, got {describe(value)}", field=key)
    assert isinstance(value, Sequence)
    why_text = f" ({why})" if why else ""
    if length is not None and len(value) != length:
        raise ScenarioError(
            f"must have {length} value{'s' if length != 1 else ''}{why_text}, got {len(value)}",
            field=key,
        )
    if len(value) < min_length:
        raise ScenarioError(
            f"must have at least {min_length} value{'s' if min_length != 1 else ''}{why_text}, "
            f"got {len(value)}",
            field=key,
        )
    return tuple(real(v, key, element=i) for i, v in enumerate(value))


def positive_vector(value: object, key: str, *, length: int | None = None, why: str = "",
                     min_length: int = 0) -> tuple[float, ...]:
    """Return ``value`` as a tuple of floats > 0 (see :func:`vector`).

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        length: The exact number of values; ``None``: any.
        why: Why that length, for the message.
        min_length: The least number of values.

    Returns:
        The floats.

    Raises:
        ScenarioError: If :func:`vector` refuses ``value`` or an element is not > 0.
    """
    xs = vector(value, key, length=length, why=why, min_length=min_length)
    for i, x in enumerate(xs):
        if not x > 0.0:
            raise ScenarioError(f"element {i} must be > 0, got {x!r}", field=key)
    return xs


def string(value: object, key: str, *, nonempty: bool = False) -> str:
    """Return ``value`` if it is a string.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        nonempty: Also refuse a string of whitespace only.

    Returns:
        The string, unchanged.

    Raises:
        ScenarioError: If ``value`` is not a string, or is blank under ``nonempty``.
    """
    if not isinstance(value, str):
        raise ScenarioError(f"must be a string, got {describe(value)}", field=key)
    if nonempty and not value.strip():
        raise ScenarioError("must be a non-empty string", field=key)
    return value


def choice(
    value: object,
    key: str,
    valid: Sequence[str],
    *,
    planned: Sequence[str] = (),
    what: str = "value",
) -> str:
    """Return ``value`` if it is one of ``valid``.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        valid: The allowed strings.
        planned: Values named in the specification but not available in this version;
            they get their own message.
        what: What the value is, for the message (e.g. ``"controller kind"``).

    Returns:
        The string, unchanged.

    Raises:
        ScenarioError: If ``value`` is not a string, is planned, or is unknown.
    """
    if not isinstance(value, str):
        raise ScenarioError(
            f"must be a string, one of {quoted(valid)}; got {describe(value)}", field=key
        )
    if value in valid:
        return value
    if value in planned:
        raise ScenarioError(
            f"{what} {value!r} is not available in this version; available: {quoted(valid)}",
            field=key,
        )
    raise ScenarioError(f"unknown {what} {value!r}; valid: {quoted(valid)}", field=key)


def arm_model(value: object, key: str) -> str:
    """Return ``value`` if it is an arm model: ``"planar"`` or ``"urdf:NAME_OR_PATH"``.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).

    Returns:
        The model string, unchanged (see :data:`~coavoid.control.options.ARM_MODELS`).

    Raises:
        ScenarioError: If ``value`` is another string, not a string, or ``"urdf:"``
            with nothing after it.
    """
    if isinstance(value, str) and value.startswith("urdf:"):
        if not value[5:].strip():
            raise ScenarioError("'urdf:' needs a robot name or a file path after it, e.g. "
                                "'urdf:panda'", field=key)
        return value
    return choice(value, key, ("planar",), what="arm model")


def arm_index(value: object, key: str, element: int) -> int:
    """Return ``value`` as an arm index (an integer >= 0).

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        element: The index of ``value`` in its list, for the message.

    Returns:
        The index.

    Raises:
        ScenarioError: If ``value`` is a bool, not an integer, or negative.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ScenarioError(
            f"element {element} must be an arm index (an integer), got {describe(value)}",
            field=key,
        )
    index = int(value)
    if index < 0:
        raise ScenarioError(f"element {element} must be >= 0, got {index}", field=key)
    return index


def join_field(path: str, key: object) -> str:
    """Return the dotted field ``path.key`` (``key`` alone at the top level).

    Args:
        path: The dotted path of the table ("" at the top level).
        key: The key in that table.

    Returns:
        The dotted field.
    """
    return f"{path}.{key}" if path else str(key)


@contextmanager
def within(prefix: str) -> Iterator[None]:
    """Re-raise a :class:`ScenarioError` with ``prefix`` prepended to its field.

    Args:
        prefix: The dotted path of the table being read, e.g. ``"arms[0]"``.

    Yields:
        Nothing; the body runs inside the context.

    Raises:
        ScenarioError: The error of the body, its field ``prefix.field`` (``prefix`` when
            it had none).
    """
    try:
        yield
    except ScenarioError as exc:
        field = join_field(prefix, exc.field) if exc.field else prefix
        raise ScenarioError(exc.reason, field=field or None) from None



def factor_or_list(value: object, key: str, *, allow_inf: bool = False
                    ) -> float | tuple[float, ...]:
    """Return a number > 0, or a list of numbers > 0 (one per arm, checked by the Scenario).

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        allow_inf: Also accept +inf (see :func:`real`).

    Returns:
        The float, or a tuple of floats.

    Raises:
        ScenarioError: If ``value`` is an empty list, or it or an element is not > 0.
    """
    if is_list(value):
        assert isinstance(value, Sequence)
        if not value:
            raise ScenarioError("must be a number or a non-empty list (one per arm)", field=key)
        out = []
        for i, v in enumerate(value):
            x = real(v, key, allow_inf=allow_inf, element=i)
            if not x > 0.0:
                hint = " (inf for none)" if allow_inf else ""
                raise ScenarioError(f"element {i} must be > 0{hint}, got {x!r}", field=key)
            out.append(x)
        return tuple(out)
    return positive(value, key, allow_inf=allow_inf)


def count(value: object, key: str, what: str) -> int:
    """Return ``value`` as an integer >= 0.

    Args:
        value: The value read.
        key: The dotted key the value came from (the error's ``field``).
        what: What is counted, for the message.

    Returns:
        The integer.

    Raises:
        ScenarioError: If ``value`` is a bool, not an integer, or negative.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise ScenarioError(f"must be an integer >= 0 ({what}), got {describe(value)}",
                            field=key)
    return int(value)



def keys_of(cls: type, *, exclude: Sequence[str] = ()) -> tuple[str, ...]:
    """Return the TOML keys of a spec dataclass: its fields not marked ``toml=False``.

    Args:
        cls: The dataclass.
        exclude: Field names to leave out.

    Returns:
        The keys, in the order of the fields.
    """
    return tuple(
        f.name
        for f in dataclasses.fields(cls)
        if f.metadata.get("toml", True) and f.name not in exclude
    )



def table(value: object, path: str, label: str) -> Mapping[str, Any]:
    """Return ``value`` if it is a TOML table (a mapping).

    Args:
        value: The value read.
        path: Its dotted path (the error's ``field``; "" at the top level).
        label: How the message names it, e.g. ``"[controller]"``.

    Returns:
        The mapping, unchanged.

    Raises:
        ScenarioError: If ``value`` is not a mapping.
    """
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{label} must be a table, got {describe(value)}",
                            field=path or None)
    return value


def check_keys(
    table: Mapping[Any, Any],
    valid: Sequence[str],
    required: Sequence[str],
    path: str,
    label: str,
) -> None:
    """Refuse unknown and missing keys of a table.

    An unknown key's message suggests the closest valid key.

    Args:
        table: The table read.
        valid: Its allowed keys.
        required: Its required keys.
        path: Its dotted path (the prefix of the error's ``field``).
        label: How the message names it, e.g. ``"[[arms]] number 0"``.

    Raises:
        ScenarioError: For the first unknown key, or else the first missing one.
    """
    for key in table:
        if key not in valid:
            guess = difflib.get_close_matches(str(key), valid, n=1)
            hint = f" (did you mean {guess[0]!r}?)" if guess else ""
            raise ScenarioError(
                f"unknown key {str(key)!r} in {label}{hint}; valid keys: {', '.join(valid)}",
                # a key may hold any character: quote it when it is not a plain word
                field=join_field(path, key if str(key).isidentifier() else repr(str(key))),
            )
    for key in required:
        if key not in table:
            raise ScenarioError(f"required key {key!r} is missing from {label}",
                                field=join_field(path, key))


def list_of_tables(value: object, path: str, label: str) -> Sequence[Any]:
    """Return ``value`` if it is a TOML array (of tables, checked one by one by the caller).

    Args:
        value: The value read.
        path: Its dotted path (the error's ``field``).
        label: How the message names it, e.g. ``"[[arms]]"``.

    Returns:
        The sequence, unchanged.

    Raises:
        ScenarioError: If ``value`` is not a list.
    """
    if not is_list(value):
        raise ScenarioError(
            f"must be an array of tables ({label}), got {describe(value)}", field=path
        )
    assert isinstance(value, Sequence)
    return value
