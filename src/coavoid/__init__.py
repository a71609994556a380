"""coavoid: closed-form cooperative collision avoidance for several robot arms.

Reference implementation of Zhang, Ma, Zong and Stipanovic, "A Closed-Form
Cooperative Avoidance Control for Multiple m-DOF Manipulators", J. Sens. Actuator
Netw. 2026, 15, 47, with the corrections of its SPEC (true distance rate, any m).
"""

__version__ = "0.1.0"

from .api import (
    CONTROLLER_KINDS,
    from_scenario,
    make_cell,
    make_controller,
    paper_example,
    urdf_arm,
)
from .arms.planar import PlanarArm
from .cell import Capsule, Cell, Pair, State
from .control.cbf_qp import CbfQpController
from .control.cooperative import KINDS, ArmGains, Controller, ControlOutput
from .control.loop import StepResult
from .errors import CoavoidError, InputError, ScenarioError
from .sim.simulate import SimulationResult, simulate

__all__ = [
    "CONTROLLER_KINDS", "KINDS", "ArmGains", "Capsule", "CbfQpController", "Cell", "CoavoidError",
    "ControlOutput", "Controller", "InputError", "Pair", "PlanarArm", "ScenarioError",
    "SimulationResult", "State", "StepResult", "__version__", "from_scenario", "make_cell",
    "make_controller", "paper_example", "simulate", "urdf_arm",
]
