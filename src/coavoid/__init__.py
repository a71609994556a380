"""coavoid: closed-form cooperative collision avoidance for several robot arms.

Reference implementation of Zhang, Ma, Zong and Stipanovic, "A Closed-Form
Cooperative Avoidance Control for Multiple m-DOF Manipulators", J. Sens. Actuator
Netw. 2026, 15, 47, with the corrections of its SPEC (true distance rate, any m).
"""

__version__ = "0.1.0"

from .arms.planar import PlanarArm
from .cell import Cell, Pair, State
from .control.cbf_qp import CbfQpController
from .control.cooperative import KINDS, ArmGains, Controller, ControlOutput
from .errors import CoavoidError, InputError, ScenarioError
from .sim.simulate import SimulationResult, simulate

__all__ = [
    "KINDS", "ArmGains", "CbfQpController", "Cell", "CoavoidError", "ControlOutput", "Controller",
    "InputError", "Pair", "PlanarArm", "ScenarioError", "SimulationResult", "State",
    "__version__", "simulate",
]
