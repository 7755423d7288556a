"""dajax: a differentiable JAX simulator for tuning the gains of two cooperating planar arms."""

from .dynamics import contact_wrench, follower_dynamics, leader_dynamics, total_energy
from .gains import DAMPING_CASES, Gains, implied_damping, paper_gains
from .scenario import Scenario, paper_scenario
from .simulation import Trajectory, rollout
from .system import SCHEMES, Arm, DualArm, Payload, paper_system

__version__ = "0.1.0"

__all__ = [
    "SCHEMES",
    "Arm",
    "DualArm",
    "Gains",
    "Payload",
    "Scenario",
    "Trajectory",
    "contact_wrench",
    "follower_dynamics",
    "leader_dynamics",
    "paper_gains",
    "DAMPING_CASES",
    "implied_damping",
    "paper_scenario",
    "paper_system",
    "rollout",
    "total_energy",
]
