"""coavoid's cache folder: files that are costly to make and cheap to make again.

One folder holds every cache of coavoid, one subfolder per kind: ``casadi`` for the MPC's
compiled libraries (:mod:`coavoid.control.mpc.blocks`) and ``capsules`` for the capsules
fitted to each robot's collision geometry (:mod:`coavoid.model.geometry.capsule_cache`).
The folder is ``$COAVOID_CACHE_DIR`` if that is set and not empty, else
``~/.cache/coavoid``.  numba's compiled kernels go to its ``numba/<hash>`` subfolder
(:func:`configure_numba`).  See ``docs/formats.md`` (Cache folder).

An entry is named by a hash of everything it is computed from, so a changed input gives a
new name, never a stale entry.  It is written under a temporary name and renamed into
place (two processes writing at once both leave a whole file), and an entry that cannot
be read or parsed is ignored, so the caller computes it again and overwrites it.  Deleting
the folder is always safe.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

ENV = "COAVOID_CACHE_DIR"
"""The environment variable that moves the cache folder."""

__all__ = ["ENV", "NUMBA_ENV", "cache_dir", "cache_root", "configure_numba", "content_hash",
           "read_entry", "sources_hash", "write_entry"]

NUMBA_ENV = "NUMBA_CACHE_DIR"
"""numba's environment variable for its cache folder (:func:`configure_numba`)."""


def cache_root() -> Path:
    """Return the cache folder of coavoid.

    Returns:
        ``$COAVOID_CACHE_DIR`` if set and not empty, else ``~/.cache/coavoid``.
    """
    env = os.environ.get(ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "coavoid"


def cache_dir(kind: str) -> Path:
    """Return the subfolder of one kind of cache entry (not created here).

    Args:
        kind: The kind, a plain folder name such as ``"casadi"`` or ``"capsules"``.

    Returns:
        ``cache_root() / kind``.

    Raises:
        ValueError: If ``kind`` is not a plain, non-empty folder name.
    """
    if not kind or kind in (".", "..") or "/" in kind or os.sep in kind:
        raise ValueError(f"cache kind must be a plain folder name, got {kind!r}")
    return cache_root() / kind


def content_hash(*parts: bytes | str) -> str:
    """Return the SHA-256 hex digest of ``parts``, each length-prefixed (no ambiguity).

    Args:
        *parts: The inputs of an entry, as bytes or text (UTF-8).

    Returns:
        64 hexadecimal digits.
    """
    h = hashlib.sha256()
    for part in parts:
        data = part.encode() if isinstance(part, str) else bytes(part)
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def _entry_path(kind: str, key: str) -> Path:
    if not key or not all(c.isalnum() or c in "-_." for c in key) or key.startswith("."):
        raise ValueError(f"cache key must be a plain file name, got {key!r}")
    return cache_dir(kind) / f"{key}.json"


def read_entry(kind: str, key: str) -> Any | None:
    """Return the JSON value stored under ``key``, ``None`` if absent or unreadable.

    A file that is truncated, not JSON or not readable counts as absent: the caller
    computes the value again and :func:`write_entry` replaces the file.

    Args:
        kind: The cache kind (see :func:`cache_dir`).
        key: The entry's name, letters, digits, ``-``, ``_`` and ``.`` (usually a
            :func:`content_hash`).

    Returns:
        The stored value, or ``None``.

    Raises:
        ValueError: If ``kind`` or ``key`` is not a plain name.
    """
    path = _entry_path(kind, key)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def write_entry(kind: str, key: str, value: Any) -> Path | None:
    """Store ``value`` (JSON) under ``key``: written to a temporary file, renamed into place.

    A cache that cannot be written (read-only home, full disk) is skipped in silence:
    the value is only not kept for the next process.

    Args:
        kind: The cache kind (see :func:`cache_dir`).
        key: The entry's name (see :func:`read_entry`).
        value: A JSON-serialisable value; floats are written exactly (shortest repr).

    Returns:
        The entry's path, or ``None`` when it could not be written.

    Raises:
        ValueError: If ``kind`` or ``key`` is not a plain name, or ``value`` holds a
            float that is not finite.
    """
    path = _entry_path(kind, key)
    text = json.dumps(value, allow_nan=False)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{key}-", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
            os.replace(tmp, path)  # atomic: a reader sees no file or a whole one
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        return None
    return path


def sources_hash() -> str:
    """Return a short hash of coavoid's ``.py`` sources, numba's and Python's versions."""
    import sys
    from importlib import metadata

    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    try:
        h.update(metadata.version("numba").encode())
    except metadata.PackageNotFoundError:  # pragma: no cover - numba is a dependency
        pass
    h.update(sys.version.encode())
    return h.hexdigest()[:16]


def configure_numba() -> str | None:
    """Point numba's cache at ``cache_dir("numba") / sources_hash()`` unless the user chose one.

    numba's own cache (``cache=True``) checks only the source file of the function it
    compiled, not of the functions that function calls or inlines from other files.  After
    an edit of a kernel in one file (a layout constant, an inlined helper) the cached
    machine code of its callers in other files would load unchanged and run the old code:
    a silent wrong answer (measured: the four-arm planar jam read 2.51 rad from its goals
    instead of converging, from a cache older than an edit of the law's state layout).  A
    folder per hash of the sources cannot be stale.  ``import coavoid`` calls this, before
    any kernel is compiled or loaded; a ``NUMBA_CACHE_DIR`` set by the user wins.

    Returns:
        The folder set, or ``None`` when ``NUMBA_CACHE_DIR`` was already set.
    """
    import sys

    if os.environ.get(NUMBA_ENV):
        return None
    folder = str(cache_dir("numba") / sources_hash())
    os.environ[NUMBA_ENV] = folder  # numba reads it when imported; child processes inherit it
    numba = sys.modules.get("numba")
    if numba is not None:  # numba already imported: its config is read at decoration time
        numba.config.CACHE_DIR = folder
    return folder
