"""Where numba keeps coavoid's compiled kernels: a folder named by the sources' hash.

numba's own cache (``cache=True``) checks only the source file of the function it
compiled, not of the functions that function calls or inlines from other files.  After an
edit to a kernel in one file (a layout constant, an inlined helper), the cached machine
code of its callers in other files is loaded unchanged and runs the old code: a silent
wrong answer (measured: the four-arm planar jam read 2.51 rad from its goals instead of
converging, with a cache left from before an edit of the law's state layout).

So unless ``NUMBA_CACHE_DIR`` is set, :func:`configure` points numba at
``<cache folder>/numba/<hash>`` (:func:`coavoid.model.cache.cache_dir`), the hash taken
over every ``.py`` file of the package, numba's version and Python's.  Any change of the
sources then starts a fresh folder, compiled once.  A ``NUMBA_CACHE_DIR`` given by the
user wins (numba's own rules then apply).  Old folders can be deleted at any time.
"""

from __future__ import annotations

import hashlib
import os
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["ENV", "configure", "sources_hash"]

ENV = "NUMBA_CACHE_DIR"
"""numba's environment variable for its cache folder."""


def sources_hash() -> str:
    """Return a short hash of the package's ``.py`` sources, numba's and Python's versions."""
    root = Path(__file__).resolve().parent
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


def configure() -> str | None:
    """Point numba's cache at the folder of these sources unless the user chose one.

    Returns:
        The folder set, or ``None`` when ``NUMBA_CACHE_DIR`` was already set.
    """
    if os.environ.get(ENV):
        return None
    from coavoid.model.cache import cache_dir  # stdlib only: import coavoid stays light

    folder = str(cache_dir("numba") / sources_hash())
    os.environ[ENV] = folder  # numba reads it when imported (and child processes inherit it)
    numba = sys.modules.get("numba")
    if numba is not None:  # numba already imported: its config is read at decoration time
        numba.config.CACHE_DIR = folder
    return folder
