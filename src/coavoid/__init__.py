"""coavoid: closed-form cooperative collision avoidance for several robot arms.

Reference implementation of Zhang, Ma, Zong and Stipanovic, "A Closed-Form
Cooperative Avoidance Control for Multiple m-DOF Manipulators", J. Sens. Actuator
Netw. 2026, 15, 47, with the corrections described in ``docs/math.md`` (the true
distance rate, any number of joints m).
"""

from coavoid._version import __version__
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

__all__ = [
    "CONTROLLER_KINDS", "KINDS", "ArmGains", "Capsule", "CbfQpController", "Cell", "CoavoidError",
    "CollisionSetError", "ControlOutput", "Controller", "CooperativeController", "InputError",
    "NonFiniteTorqueError", "Pair", "PlanarArm", "ScenarioError",
    "SimulationResult", "State", "StepResult", "__version__", "from_scenario", "make_cell",
    "make_controller", "paper_example", "simulate", "urdf_arm",
]


def __getattr__(name: str) -> object:
    """Return the deprecated module attributes (PEP 562).

    ``coavoid.Controller`` is the old name of :class:`CooperativeController`, kept for one
    version with a :class:`DeprecationWarning`.

    Args:
        name: The attribute looked up on ``coavoid``.

    Returns:
        :class:`CooperativeController` for ``"Controller"``.

    Raises:
        AttributeError: For any other name.
    """
    if name == "Controller":
        import warnings

        warnings.warn("coavoid.Controller is renamed coavoid.CooperativeController; the old "
                      "name goes in 0.3", DeprecationWarning, stacklevel=2)
        return CooperativeController
    raise AttributeError(f"module 'coavoid' has no attribute {name!r}")
