"""One line on the terminal when coavoid's numba kernels compile (first run only).

The kernels are ``@njit(cache=True)``: the first process that calls one compiles it (a
minute or two for a first run on a 2-core machine) and writes it to numba's cache
(``__pycache__`` beside the source, or ``$NUMBA_CACHE_DIR``); later processes load it in
milliseconds.  Without a word that first minute looks like a hang, so the command line
calls :func:`announce_compiles`: the first time numba starts compiling one of coavoid's
functions in the process, :data:`MESSAGE` is written to stderr when that is a terminal
(or ``$COAVOID_COMPILE_NOTICE`` is ``1``; ``0`` silences it): a log or a test's capture
of stderr keeps only its own lines.  Numba sends its
``numba:compile`` event only when it really compiles (not when it loads a kernel from
the cache), so a warm run prints nothing.

:func:`cold_kernels` answers the same question ahead of time, for a parent process whose
workers will do the compiling (it reads numba's cache index of each kernel).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from types import ModuleType
from typing import IO, Any

MESSAGE = ("coavoid: compiling kernels, first run only (about {seconds} s on an idle "
           "2-core machine; later runs load them from numba's cache)")
"""The line written to stderr; ``{seconds}`` is :data:`COMPILE_ESTIMATE_S`."""

COMPILE_ESTIMATE_S = 90
"""Seconds to compile the kernels of a first run (measured from empty caches: a first
``coavoid run paper-dual-2dof`` took 56 s, ``two-pandas-crossing`` 94 s, ``reproduce
paper`` 76 s in all on its two processes, 61 s of it compiling; a loaded machine takes
longer)."""

_state: dict[str, Any] = {"installed": False, "said": False, "stream": None}

__all__ = ["ENV", "MESSAGE", "announce_compiles", "cold_kernels", "notice", "say_if_cold"]


def notice() -> str:
    """Return the line :func:`announce_compiles` writes.

    Returns:
        :data:`MESSAGE` with its estimate filled in.
    """
    return MESSAGE.format(seconds=COMPILE_ESTIMATE_S)


ENV = "COAVOID_COMPILE_NOTICE"
"""``1``: write the line even when stderr is not a terminal; ``0``: never write it."""


def _say() -> None:
    if _state["said"]:
        return
    _state["said"] = True
    stream = _state["stream"] or sys.stderr
    setting = os.environ.get(ENV, "").strip()
    if setting == "0":
        return
    if setting != "1":
        try:
            if not stream.isatty():  # a log or a test's capture keeps its own lines
                return
        except (AttributeError, ValueError):
            return
    print(notice(), file=stream, flush=True)


def _ours(dispatcher: Any) -> bool:
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    return module == "coavoid" or module.startswith("coavoid.")


def announce_compiles(stream: IO[str] | None = None) -> None:
    """Write :func:`notice` to ``stream`` when numba first compiles a coavoid kernel.

    Installs a numba event listener once per process (a second call only changes the
    stream); the line is written at most once per process, at the start of the first
    compile, before its seconds are spent, and only to a terminal unless
    ``$COAVOID_COMPILE_NOTICE`` is ``1``.

    Args:
        stream: Where to write; ``None``: ``sys.stderr`` at the time of writing.
    """
    _state["stream"] = stream
    if _state["installed"]:
        return
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            data = ev.data if isinstance(ev.data, dict) else {}
            if _ours(data.get("dispatcher")):
                _say()

        def on_end(self, ev: Any) -> None:
            pass

    event.register("numba:compile", _Listener())
    _state["installed"] = True


def cold_kernels(modules: Iterable[ModuleType]) -> list[str]:
    """Return the cached kernels of ``modules`` that numba's cache does not hold yet.

    A kernel is cold when its cache index is missing, unreadable or stale (numba keys the
    index on the source file's time stamp and size).  A kernel whose index exists but
    lacks the argument types of a later call still compiles then; this check does not see
    that.

    Args:
        modules: Imported modules whose ``@njit(cache=True)`` functions to check.

    Returns:
        ``module.function`` of every cold kernel, in module order.
    """
    from numba.core.dispatcher import Dispatcher

    cold: list[str] = []
    for module in modules:
        for name, obj in sorted(vars(module).items()):
            if not isinstance(obj, Dispatcher) or obj.py_func.__module__ != module.__name__:
                continue
            cache = getattr(obj, "_cache", None)
            cache_file = getattr(cache, "_cache_file", None)
            if cache_file is None:  # not cache=True: compiled in every process anyway
                continue
            try:
                held = bool(cache_file._load_index())
            except Exception:  # noqa: BLE001 - any unreadable index counts as cold
                held = False
            if not held:
                cold.append(f"{module.__name__}.{name}")
    return cold


def say_if_cold(modules: Iterable[ModuleType]) -> bool:
    """Write :func:`notice` now (once per process) when any kernel of ``modules`` is cold.

    For a process whose workers will compile: they start silent, so the parent says it.

    Args:
        modules: Imported modules whose cached kernels to check (see
            :func:`cold_kernels`).

    Returns:
        Whether the line is due (written, or not written only because stderr is not a
            terminal), now or before.
    """
    if cold_kernels(modules):
        _say()
    return bool(_state["said"])
