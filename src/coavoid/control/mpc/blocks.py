"""Per-arm building blocks of the MPC's nonlinear program, optionally compiled to C.

The dynamics of a cell are block-diagonal per arm, and the arms of a campaign have 2 or 3
links.  So the expensive pieces of :mod:`coavoid.control.mpc.controller` — one interval of the
model (``substeps`` RK4 steps of the gravity-compensated arm under a held torque), its
Jacobian and the Hessian of its multiplier-weighted sum — are built once per arm
*structure* ``(n_links, substeps)``, with the arm's numbers (lengths, centres of mass,
masses, inertias, base pose, gravity: :class:`~coavoid.model.arms.planar_symbolic.SymbolicArm`)
and the interval length as inputs.  The program then evaluates them over all intervals
and arms (``Function.map``) instead of one inlined expression of the whole horizon.
``C qd`` is taken in its recursive Newton-Euler form
(:func:`~coavoid.model.arms.planar_symbolic.coriolis_vector_recursive`, the same vector as the
Christoffel form to round-off): for three links it cuts the Hessian block from 114,000
to 37,000 operations.

With a C compiler, the three functions are generated with CasADi's code generator and
compiled once per machine into a shared library kept in the cache directory
(the ``casadi`` subfolder of ``$COAVOID_CACHE_DIR``, else of ``~/.cache/coavoid``: see
:mod:`coavoid.model.cache`), named by the structure, the
casadi version and a hash of the generated code: a changed model gives a new file, never
a stale one.  A library is built under a temporary name and renamed into place, so two
processes building at once both end with a complete file.  Without a compiler (or when
the build fails, or with ``COAVOID_MPC_COMPILE=0``) the same functions run in CasADi's
virtual machine: the same numbers, slower.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from coavoid.model.arms import planar_symbolic as sym
from coavoid.model.cache import cache_dir as shared_cache_dir

CACHE_KIND = "casadi"
"""The subfolder of coavoid's cache folder that holds the compiled libraries."""

#: Flags of the build.  -O1 runs the generated code about 16 times faster than CasADi's
#: virtual machine; -O0 only 2.4 times; -O2 compiles twice as long for no measurable gain.
CFLAGS = ("-O1", "-fPIC", "-shared")
COMPILE_TIMEOUT_S = 1800.0


@dataclass(frozen=True)
class ArmBlocks:
    """The functions of one arm structure (``n`` links, ``substeps`` RK4 steps).

    Attributes:
        n: Number of links.
        substeps: RK4 steps per interval.
        F: ``F(x, u, p, h) -> x+``: one interval of length ``h`` [s] from
            ``x = [q, qd]`` [rad, rad/s] under the held torque ``u`` [N m], for the arm
            parameters ``p`` (``4 n + 5`` values).
        J: ``J(x, u, p, h) -> nz``: the nonzeros of ``d x+ / d[u, x]`` (``2n x 3n``).
        H: ``H(x, u, p, h, lam) -> nz``: the nonzeros of the upper triangle of the
            Hessian of ``lam . x+`` over ``[u, x]``.
        jac_rows: Row of each nonzero of ``J``.
        jac_cols: Column of each nonzero of ``J``.
        hess_rows: Row of each nonzero of ``H`` (``hess_rows <= hess_cols``).
        hess_cols: Column of each nonzero of ``H``.
        backend: ``"compiled"`` (C, loaded from ``library``) or ``"virtual"`` (CasADi's
            virtual machine).
        library: The shared library of the compiled functions, ``None`` when virtual.
        compile_s: Time spent building the library in this process [s] (0 when it was
            cached or not built).
    """

    n: int
    substeps: int
    F: ca.Function
    J: ca.Function
    H: ca.Function
    jac_rows: np.ndarray
    jac_cols: np.ndarray
    hess_rows: np.ndarray
    hess_cols: np.ndarray
    backend: str
    library: Path | None = None
    compile_s: float = 0.0


def cache_dir() -> Path:
    """Return the cache folder of the compiled libraries.

    Returns:
        The ``casadi`` subfolder of coavoid's cache folder
            (:func:`coavoid.model.cache.cache_root`: ``$COAVOID_CACHE_DIR``, else
            ``~/.cache/coavoid``).
    """
    return shared_cache_dir(CACHE_KIND)


def compile_allowed(mode: str) -> bool:
    """Return whether ``mode`` and ``$COAVOID_MPC_COMPILE`` allow the compiled path.

    Args:
        mode: ``"auto"`` (compile when possible) or ``"never"``.

    Returns:
        True for ``"auto"`` unless ``$COAVOID_MPC_COMPILE`` is ``0``, ``no``, ``false``,
            ``never`` or ``off``.

    Raises:
        ValueError: If ``mode`` is neither ``"auto"`` nor ``"never"``.
    """
    if mode not in ("auto", "never"):
        raise ValueError(f"unknown compile mode {mode!r}; valid: auto, never")
    env = os.environ.get("COAVOID_MPC_COMPILE", "").strip().lower()
    return mode == "auto" and env not in ("0", "no", "false", "never", "off")


def compiler() -> str | None:
    """Return the C compiler to use.

    Returns:
        ``$CC``, else ``cc`` or ``gcc``, the first found on the path; ``None`` if none is.
    """
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return name
    return None


def nonzeros(m: Any) -> Any:
    """Return the structural nonzeros of an SX matrix as one dense column.

    Args:
        m: A CasADi ``SX`` matrix.

    Returns:
        A dense ``SX`` column of its nonzeros (``0 x 1`` when there are none).
    """
    nz = m.nonzeros()
    return ca.vertcat(*nz) if nz else ca.SX(0, 1)


def _symbolic(n: int, substeps: int) -> tuple[ca.Function, ca.Function, ca.Function,
                                               tuple[np.ndarray, ...]]:
    arm = sym.SymbolicArm(n)
    p = arm.params
    q, qd, u = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("u", n)
    h = ca.SX.sym("h")
    x = ca.vertcat(q, qd)
    ode = ca.Function("ode", [x, u, p],
                      [ca.vertcat(qd, sym.compensated_acceleration(arm, q, qd, u,
                                                                   recursive=True))])
    hs = h / substeps
    xs = x
    for _ in range(substeps):  # classical RK4 with u held
        k1 = ode(xs, u, p)
        k2 = ode(xs + 0.5 * hs * k1, u, p)
        k3 = ode(xs + 0.5 * hs * k2, u, p)
        k4 = ode(xs + hs * k3, u, p)
        xs = xs + (hs / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    z = ca.vertcat(u, x)
    lam = ca.SX.sym("lam", 2 * n)
    jac = ca.jacobian(xs, z)
    hess = ca.triu(ca.hessian(ca.dot(lam, xs), z)[0])
    jr, jc = (np.asarray(v, dtype=np.int64) for v in jac.sparsity().get_triplet())
    hr, hc = (np.asarray(v, dtype=np.int64) for v in hess.sparsity().get_triplet())
    tag = f"coavoid_mpc_arm{n}_s{substeps}"
    F = ca.Function(f"{tag}_F", [x, u, p, h], [xs], ["x", "u", "p", "h"], ["xn"])
    J = ca.Function(f"{tag}_J", [x, u, p, h], [nonzeros(jac)],
                    ["x", "u", "p", "h"], ["jac"])
    H = ca.Function(f"{tag}_H", [x, u, p, h, lam], [nonzeros(hess)],
                    ["x", "u", "p", "h", "lam"], ["hess"])
    return F, J, H, (jr, jc, hr, hc)


def _build_library(funcs: tuple[ca.Function, ...], tag: str, cc: str) -> tuple[Path, float]:
    """Return the shared library of ``funcs`` in the cache (built if absent).

    Also return the build time (0 when it was there).
    """
    cg = ca.CodeGenerator(f"{tag}.c", {"with_header": False})
    for f in funcs:
        cg.add(f)
    code = cg.dump()
    digest = hashlib.sha256(code.encode()).hexdigest()[:16]
    ver = str(ca.CasadiMeta.version()).replace(".", "_")
    folder = cache_dir()
    lib = folder / f"{tag}_casadi{ver}_{digest}.so"
    if lib.is_file():
        return lib, 0.0
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=folder, prefix=f".{tag}-") as tmp:
        src = Path(tmp) / f"{tag}.c"
        src.write_text(code)
        out = Path(tmp) / lib.name
        subprocess.run([cc, *CFLAGS, str(src), "-o", str(out), "-lm"], check=True,
                       capture_output=True, timeout=COMPILE_TIMEOUT_S)
        os.replace(out, lib)  # atomic: another process sees no file or a whole one
    return lib, time.perf_counter() - t0


_CACHE: dict[tuple[int, int, bool], ArmBlocks] = {}


def arm_blocks(n: int, substeps: int, compile: bool = True) -> ArmBlocks:
    """Return the blocks of an ``n``-link arm with ``substeps`` RK4 steps per interval.

    Compiled when ``compile`` and a C compiler allow it (kept per process; the library
    per machine).  A failed build warns and falls back to CasADi's virtual machine.

    Args:
        n: Number of links.
        substeps: RK4 steps per interval.
        compile: Try the compiled path.

    Returns:
        The blocks (``backend`` says which path serves them).

    Warns:
        RuntimeWarning: If building the compiled model failed.
    """
    key = (int(n), int(substeps), bool(compile))
    if key in _CACHE:
        return _CACHE[key]
    F, J, H, (jr, jc, hr, hc) = _symbolic(int(n), int(substeps))
    blocks = ArmBlocks(n=int(n), substeps=int(substeps), F=F, J=J, H=H, jac_rows=jr,
                       jac_cols=jc, hess_rows=hr, hess_cols=hc, backend="virtual")
    cc = compiler() if compile else None
    if cc is not None:
        tag = f"coavoid_mpc_arm{n}_s{substeps}"
        try:
            lib, spent = _build_library((F, J, H), tag, cc)
            ext = [ca.external(f.name(), str(lib)) for f in (F, J, H)]
        except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
            warnings.warn(f"mpc: building the compiled model of a {n}-link arm failed "
                          f"({exc}); using CasADi's virtual machine", RuntimeWarning,
                          stacklevel=2)
        else:
            blocks = ArmBlocks(n=int(n), substeps=int(substeps), F=ext[0], J=ext[1],
                               H=ext[2], jac_rows=jr, jac_cols=jc, hess_rows=hr,
                               hess_cols=hc, backend="compiled", library=lib,
                               compile_s=spent)
    _CACHE[key] = blocks
    return blocks
