"""coavoid: closed-form cooperative collision avoidance for several robot arms.

Reference implementation of Zhang, Ma, Zong and Stipanovic, "A Closed-Form
Cooperative Avoidance Control for Multiple m-DOF Manipulators", J. Sens. Actuator
Netw. 2026, 15, 47, with the corrections described in ``docs/math.md`` (the true
distance rate, any number of joints m).

The names below are loaded on first use (PEP 562), so ``import coavoid`` and the command
line do not pay for modules a command does not need (numba kernels, the CBF-QP
filter).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from coavoid._version import __version__
from coavoid.model.cache import configure_numba as _configure_numba

_configure_numba()  # before any kernel is compiled or loaded (coavoid.model.cache)

if TYPE_CHECKING:  # what the lazy names are, for type checkers and readers
    from coavoid.api import (
        CONTROLLER_KINDS,
        from_scenario,
        make_cell,
        make_controller,
        paper_example,
        urdf_arm,
    )
    from coavoid.control.base import ControlOutput
    from coavoid.control.cbf_qp.controller import CbfQpController
    from coavoid.control.cooperative.controller import KINDS, CooperativeController
    from coavoid.control.gains import ArmGains
    from coavoid.control.loop import StepResult
    from coavoid.errors import (
        CoavoidError,
        CollisionSetError,
        InputError,
        NonFiniteTorqueError,
        ScenarioError,
    )
    from coavoid.model.arms.planar import PlanarArm
    from coavoid.model.cell import Capsule, Cell, Pair, State
    from coavoid.sim.simulate import SimulationResult, simulate

_LAZY = {
    **dict.fromkeys(("CONTROLLER_KINDS", "from_scenario", "make_cell", "make_controller",
                     "paper_example", "urdf_arm"), "coavoid.api"),
    "ControlOutput": "coavoid.control.base",
    "CbfQpController": "coavoid.control.cbf_qp.controller",
    "KINDS": "coavoid.control.cooperative.controller",
    "CooperativeController": "coavoid.control.cooperative.controller",
    "ArmGains": "coavoid.control.gains",
    "StepResult": "coavoid.control.loop",
    **dict.fromkeys(("CoavoidError", "CollisionSetError", "InputError",
                     "NonFiniteTorqueError", "ScenarioError"), "coavoid.errors"),
    "PlanarArm": "coavoid.model.arms.planar",
    **dict.fromkeys(("Capsule", "Cell", "Pair", "State"), "coavoid.model.cell"),
    **dict.fromkeys(("SimulationResult", "simulate"), "coavoid.sim.simulate"),
}

__all__ = [
    "CONTROLLER_KINDS", "KINDS", "ArmGains", "Capsule", "CbfQpController", "Cell", "CoavoidError",
    "CollisionSetError", "ControlOutput", "Controller", "CooperativeController", "InputError",
    "NonFiniteTorqueError", "Pair", "PlanarArm", "ScenarioError",
    "SimulationResult", "State", "StepResult", "__version__", "from_scenario", "make_cell",
    "make_controller", "paper_example", "simulate", "urdf_arm",
]


def __getattr__(name: str) -> object:
    """Load a public name on first use; the deprecated module attributes (PEP 562).

    ``coavoid.Controller`` is the old name of :class:`CooperativeController`, kept for one
    version with a :class:`DeprecationWarning`.

    Args:
        name: The attribute looked up on ``coavoid``.

    Returns:
        The public object of that name; :class:`CooperativeController` for
            ``"Controller"``.

    Raises:
        AttributeError: For any other name.
    """
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # the next lookup is a plain attribute
        return value
    if name == "Controller":
        import warnings

        warnings.warn("coavoid.Controller is renamed coavoid.CooperativeController; the old "
                      "name goes in 0.3", DeprecationWarning, stacklevel=2)
        return __getattr__("CooperativeController")
    raise AttributeError(f"module 'coavoid' has no attribute {name!r}")


def __dir__() -> list[str]:
    """Return the module's names, the lazy ones included.

    Returns:
        The sorted names.
    """
    return sorted(set(globals()) | set(__all__))
