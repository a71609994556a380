"""Reading TOML files and text into plain data, with one-line :class:`ScenarioError` messages.

Shared by scenario and campaign files.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from coavoid.errors import ScenarioError
from coavoid.scenarios.validate import MAX_DEPTH, too_deep

__all__ = ["one_line", "read_toml", "toml_data", "tomllib"]


def one_line(text: str) -> str:
    """Return ``text`` on one line: every run of whitespace becomes one space.

    Args:
        text: Any text.

    Returns:
        The text, stripped, with single spaces.
    """
    return " ".join(text.split())


def toml_data(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text.

    Args:
        text: The TOML text.
        source: What the text came from, for the error message (a path, ``"<string>"``).

    Returns:
        The parsed tables as plain data.

    Raises:
        ScenarioError: If the text is not valid TOML (one line naming ``source``).
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"invalid TOML in {source}: {one_line(str(exc))}") from None
    except RecursionError:  # tomllib recurses once per level of nesting
        raise ScenarioError(f"invalid TOML in {source}: arrays or inline tables nested more "
                            f"than {MAX_DEPTH} levels deep", field=_deep_key(text)) from None
    deep = too_deep(data)
    if deep is not None:
        raise ScenarioError(f"arrays or inline tables nested more than {MAX_DEPTH} levels "
                            f"deep in {source}", field=deep or None)
    return data


def _deep_key(text: str) -> str | None:
    """Return the dotted key whose value opens more than :data:`MAX_DEPTH` brackets.

    A scan of the text that does not parse it (the parser's recursion failed): strings
    and comments are skipped, table headers are followed, and the key is the one that
    starts the line where the nesting began.  ``None`` when no key is found.
    """
    table, key, depth = "", "", 0
    seen: dict[str, int] = {}
    i, n = 0, len(text)
    line_start = True
    while i < n:
        c = text[i]
        if c in "\"'":
            quote = text[i:i + 3] if text[i:i + 3] in ('"""', "'''") else c
            end = text.find(quote, i + len(quote))
            while end > 0 and quote[0] == '"' and text[end - 1] == "\\":
                end = text.find(quote, end + 1)
            i = n if end < 0 else end + len(quote)
            line_start = False
            continue
        if c == "#":
            end = text.find("\n", i)
            i = n if end < 0 else end
            continue
        if c == "\n":
            line_start = True
        elif depth == 0 and line_start and c == "[":
            end = text.find("\n", i)
            end = n if end < 0 else end
            header = text[i:end].split("#")[0].strip()
            table = header.strip("[]").strip()
            if header.startswith("[["):  # an array of tables: its entries are numbered
                seen[table] = seen.get(table, -1) + 1
                table = f"{table}[{seen[table]}]"
            i = end
            continue
        elif depth == 0 and c == "=":
            line = text[text.rfind("\n", 0, i) + 1:i].strip()
            key = f"{table}.{line}" if table else line
        elif c in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                return key or None
        elif c in "]}":
            depth = max(depth - 1, 0)
        if not c.isspace():
            line_start = False
        i += 1
    return None


def read_toml(path: Path) -> dict[str, Any]:
    """Read and parse a TOML file.

    Args:
        path: The file.

    Returns:
        The parsed tables as plain data.

    Raises:
        ScenarioError: If the file cannot be read, is not UTF-8 text or not valid TOML.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"cannot read {path}: {one_line(exc.strerror or str(exc))}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"invalid TOML in {path}: not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    return toml_data(text, str(path))
