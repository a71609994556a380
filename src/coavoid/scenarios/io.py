"""Reading scenarios, and the command line's ``--set KEY=VALUE`` overrides.

A scenario is a TOML file, TOML text or a mapping of the same structure (the keys:
``docs/scenarios.md``), checked key by key: unknown and missing keys are refused with the
dotted path of the key.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from coavoid.errors import InputError, ScenarioError
from coavoid.scenarios import validate as val
from coavoid.scenarios.catalog import builtin_scenarios
from coavoid.scenarios.schema import (
    ArmSpec,
    CapsuleSpec,
    ControllerSpec,
    PairSpec,
    PlantSpec,
    SafetySpec,
    Scenario,
)
from coavoid.scenarios.tomlfile import one_line, read_toml, toml_data, tomllib
from coavoid.scenarios.validate import MAX_DEPTH, too_deep

__all__ = ["load_scenario", "load_with_overrides", "loads_scenario", "parse_scenario",
           "read_scenario_file", "set_key"]


_TOP_KEYS = val.keys_of(Scenario)
_CONTROLLER_KEYS = val.keys_of(ControllerSpec)
_SAFETY_KEYS = val.keys_of(SafetySpec)
_PAIR_KEYS = val.keys_of(PairSpec)
_ARM_KEYS = val.keys_of(ArmSpec)
_CAPSULE_KEYS = val.keys_of(CapsuleSpec)
_PLANT_KEYS = val.keys_of(PlantSpec)


def _parse_controller(value: object) -> ControllerSpec:
    table = val.table(value, "controller", "[controller]")
    val.check_keys(table, _CONTROLLER_KEYS, (), "controller", "[controller]")
    with val.within("controller"):
        return ControllerSpec(**table)


def _parse_plant(value: object) -> PlantSpec:
    table = val.table(value, "plant", "[plant]")
    val.check_keys(table, _PLANT_KEYS, (), "plant", "[plant]")
    with val.within("plant"):
        return PlantSpec(**table)


def _parse_pair(value: object, path: str) -> PairSpec:
    table = val.table(value, path, "each [[safety.pairs]] entry")
    val.check_keys(table, _PAIR_KEYS, ("arms",), path, "[[safety.pairs]]")
    with val.within(path):
        return PairSpec(**table)


def _parse_safety(value: object) -> SafetySpec:
    table = val.table(value, "safety", "[safety]")
    val.check_keys(table, _SAFETY_KEYS, ("r", "R"), "safety", "[safety]")
    kwargs = dict(table)
    if "pairs" in kwargs:
        raw_pairs = val.list_of_tables(kwargs["pairs"], "safety.pairs", "[[safety.pairs]]")
        kwargs["pairs"] = tuple(
            _parse_pair(raw, f"safety.pairs[{k}]") for k, raw in enumerate(raw_pairs)
        )
    with val.within("safety"):
        return SafetySpec(**kwargs)


def _parse_arm(value: object, index: int) -> ArmSpec:
    path = f"arms[{index}]"
    table = val.table(value, path, "each [[arms]] entry")
    label = f"[[arms]] number {index}"
    val.check_keys(table, _ARM_KEYS, ("model",), path, label)
    with val.within(path):
        model = val.arm_model(table["model"], "model")
    required = ("q0", "q_goal", "links") if model == "planar" else ("q0", "q_goal")
    val.check_keys(table, _ARM_KEYS, required, path, label)
    kwargs = dict(table)
    if "name" in kwargs:
        with val.within(path):
            val.string(kwargs["name"], "name", nonempty=True)
    else:
        kwargs["name"] = f"arm{index}"
    if "capsules" in kwargs:
        raw_caps = val.list_of_tables(kwargs["capsules"], f"{path}.capsules",
                                   "[[arms.capsules]]")
        caps = []
        for k, raw in enumerate(raw_caps):
            cpath = f"{path}.capsules[{k}]"
            ctable = val.table(raw, cpath, "each [[arms.capsules]] entry")
            val.check_keys(ctable, _CAPSULE_KEYS, ("body", "a", "b", "radius"), cpath,
                        "[[arms.capsules]]")
            with val.within(cpath):
                caps.append(CapsuleSpec(**ctable))
        kwargs["capsules"] = tuple(caps)
    with val.within(path):
        return ArmSpec(**kwargs)


def parse_scenario(data: Mapping[str, Any], *, source: str = "<dict>") -> Scenario:
    """Validate a mapping with the structure of a scenario TOML file.

    The top level needs ``name``, ``duration``, ``dt``, ``[safety]`` (with ``r`` and
    ``R``) and at least one ``[[arms]]`` entry (with ``model``, ``q0``, ``q_goal``, and
    ``links`` for a planar arm); an arm without ``name`` is named ``arm<index>``.

    Args:
        data: The scenario's tables as plain data.
        source: Where the data came from (kept as :attr:`Scenario.source`).

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: For anything that does not fit (an unknown or missing key, a
            value of the wrong type or range), with ``field`` set to the key's dotted
            path.
    """
    top = val.table(data, "", "a scenario")
    deep = too_deep(top)
    if deep is not None:  # before anything recurses into it (repr, deepcopy)
        raise ScenarioError(f"arrays or tables nested more than {MAX_DEPTH} levels deep",
                            field=deep or None)
    val.check_keys(top, _TOP_KEYS, ("name", "duration", "dt", "safety", "arms"), "",
                "the top level")
    controller = _parse_controller(top.get("controller", {}))
    safety = _parse_safety(top["safety"])
    raw_arms = val.list_of_tables(top["arms"], "arms", "[[arms]]")
    if not raw_arms:
        raise ScenarioError("is empty; at least one arm ([[arms]] table) is required",
                            field="arms")
    arms = tuple(_parse_arm(raw, i) for i, raw in enumerate(raw_arms))
    plant = _parse_plant(top.get("plant", {}))
    rest = {k: v for k, v in top.items() if k not in ("controller", "safety", "arms", "plant")}
    return Scenario(**rest, controller=controller, safety=safety, arms=arms, plant=plant,
                    source=source)


def loads_scenario(text: str, *, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML text.

    Args:
        text: The TOML text of a scenario.
        source: What the text came from, for messages and :attr:`Scenario.source`.

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: If ``text`` is not a string, not valid TOML or not a valid
            scenario.
    """
    if not isinstance(text, str):
        raise ScenarioError(f"scenario text must be a string, got {val.describe(text)}")
    return parse_scenario(toml_data(text, source), source=source)


def read_scenario_file(path: Path) -> dict[str, Any]:
    """Read a scenario file's data: TOML, or the ``scenario.json`` of a run directory.

    A run writes the scenario it ran as JSON (``docs/formats.md``); a file ending in
    ``.json`` is read as that, any other as TOML.

    Args:
        path: The file.

    Returns:
        The parsed data.

    Raises:
        ScenarioError: If the file cannot be read or is not valid JSON (TOML: as
            :func:`~coavoid.scenarios.tomlfile.read_toml`).
    """
    if path.suffix.lower() != ".json":
        return read_toml(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"cannot read {path}: {one_line(exc.strerror or str(exc))}") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise ScenarioError(f"invalid JSON in {path}: {one_line(str(exc))}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: a scenario is a JSON object, got {val.describe(data)}")
    return data


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a scenario from a TOML file (or a run's ``scenario.json``), or a built-in by name.

    An existing file wins over a built-in of the same name.

    Args:
        name_or_path: A file path or a built-in scenario's name (``coavoid scenarios``
            lists them).

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: If ``name_or_path`` is not a path, names neither a file nor a
            built-in scenario, or the file is unreadable, not TOML or not a valid
            scenario.
    """
    try:
        text_name = os.fspath(name_or_path)
    except TypeError:
        raise ScenarioError(
            f"a scenario is a file path or a built-in name, got {val.describe(name_or_path)}"
        ) from None
    if not isinstance(text_name, str):
        text_name = os.fsdecode(text_name)
    path = Path(text_name)
    if not path.is_file():
        builtins = builtin_scenarios()
        if text_name in builtins:
            path = builtins[text_name]
        elif path.exists():
            raise ScenarioError(f"{text_name} is not a file (a scenario is a .toml file, or a "
                                "run's scenario.json)")
        else:
            raise ScenarioError(
                f"no scenario file {text_name} and no built-in scenario of that name "
                "(`coavoid scenarios` lists the built-in names)"
            )
    return parse_scenario(read_scenario_file(path), source=str(path))


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set the dotted key ``dotted`` (e.g. ``a.b[1].c``) in nested TOML data, in place.

    Missing tables on the way are created; list entries must exist (negative indices
    count from the end).

    Args:
        data: The TOML data to change.
        dotted: The key: names separated by ``.``, each optionally indexed ``[k]``.
        value: The new value.

    Raises:
        InputError: For a bad index, a name on the way that is not a table, or an index
            outside its list.
    """
    cur: Any = data
    parts = dotted.split(".")
    for n, part in enumerate(parts):
        last = n == len(parts) - 1
        idx = None
        if part.endswith("]") and "[" in part:
            part, _, rest = part.partition("[")
            try:
                idx = int(rest[:-1])
            except ValueError:
                raise InputError(f"--set {dotted}: bad index {rest[:-1]!r}") from None
        if idx is None:
            if last:
                cur[part] = value
                return
            cur = cur.setdefault(part, {})
            if not isinstance(cur, dict):
                raise InputError(f"--set {dotted}: {part!r} is not a table")
        else:
            seq = cur.get(part)
            if not isinstance(seq, list) or not -len(seq) <= idx < len(seq):
                raise InputError(f"--set {dotted}: no {part}[{idx}] in the scenario")
            if last:
                seq[idx] = value
                return
            cur = seq[idx]


def load_with_overrides(name_or_path: str, sets: Sequence[str] | None = None) -> Scenario:
    """Load a scenario as :func:`load_scenario` does, with the command line's overrides.

    The overrides are applied to the file's data (with :func:`set_key`) before it is
    validated.

    Args:
        name_or_path: A file path or a built-in scenario's name.
        sets: ``KEY=VALUE`` items, the value a TOML value or else a bare word taken as a
            string; ``None`` or empty: none.

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: If the scenario is not found, unreadable or (after the overrides)
            not valid.
        InputError: If an item is not ``KEY=VALUE`` or its key does not fit the data.
    """
    if not sets:
        return load_scenario(name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        builtins = builtin_scenarios()
        if name_or_path not in builtins:
            return load_scenario(name_or_path)  # raises the standard "not found" error
        path = builtins[name_or_path]
    data = read_scenario_file(path)
    for item in sets:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise InputError(f"--set {_cut(item)!r}: expected KEY=VALUE, e.g. controller.kv=500")
        key = key.strip()
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text  # a bare word: take it as a string
        except RecursionError:
            value = None
        if value is None or too_deep(value, MAX_DEPTH - key.count(".") - 1) is not None:
            raise ScenarioError(f"--set: arrays or inline tables nested more than {MAX_DEPTH} "
                                "levels deep", field=key)
        set_key(data, key, value)
    deep = too_deep(data)
    if deep is not None:
        raise ScenarioError(f"--set: keys nested more than {MAX_DEPTH} levels deep",
                            field=deep or None)
    return parse_scenario(data, source=str(path))


def _cut(text: str, limit: int = 60) -> str:
    """Return ``text`` cut to ``limit`` characters for a message."""
    return text if len(text) <= limit else text[:limit - 3] + "..."
