"""dajax: a differentiable JAX simulator for tuning the gains of two cooperating planar arms.

Every public name is here, flat (``dajax.rollout``, ``dajax.tune``, ``dajax.sweep``, ...);
the modules hold the implementation and are named for what they hold.
"""

from ._version import __version__
from .core.compile_cache import use_compilation_cache
from .core.jobs import in_job, is_lead, start_job
from .core.storage import load_checkpoint, save_checkpoint
from .core.xla_flags import ONE_FUNCTION_LOOPS, add_xla_flags, host_devices
from .model.controllers import FOLLOWER_LAWS, Measurement, follower_law
from .model.dynamics import (
    contact_jacobian,
    contact_offset,
    contact_wrench,
    follower_dynamics,
    leader_dynamics,
    total_energy,
)
from .model.gains import (
    DAMPING_CASES,
    LEADER_PRESET,
    Gains,
    damping_fields,
    implied_damping,
    paper_gains,
)
from .model.kinematics import joint_positions, pose_jacobian, pose_jdot_qdot
from .model.scenario import Scenario, paper_scenario
from .model.stability import force_position_threshold
from .model.system import FORCE_SCHEMES, SCHEMES, Arm, DualArm, Payload, paper_system
from .simulation.integrator import PoleReport, pole_report, rk4_growth
from .simulation.metrics import trajectory_metrics
from .simulation.plant import SATURATION_KNEE, noise_draws, saturate
from .simulation.reductions import Every, Reduced, Sample, reduce_rollout
from .simulation.rollouts import Trajectory, rollout
from .simulation.start_state import InitialState, initial_state
from .simulation.stepping import closed_loop_field
from .tuning.certificates import Certificate, certify
from .tuning.checkpoints import TuneCheckpoint
from .tuning.costs import (
    TERMS,
    CostWeights,
    RunningCost,
    cost,
    cost_residuals,
    cost_terms,
    weighted_sum,
)
from .tuning.gradient_quality import GradientCheck, GradientWarning, gradient_check
from .tuning.objectives import Evaluation, Objective, objective
from .tuning.optimizers import LBFGS, OPTIMIZERS, Adam, LevenbergMarquardt, Optax
from .tuning.pareto import DEFAULT_TRADES, TRADED_TERMS, ParetoFront, ParetoPoint, pareto_front
from .tuning.robust import (
    RISKS,
    SPREAD_GROUPS,
    PlantReport,
    RobustObjective,
    evaluate_on_plants,
    risk_measure,
    robust_objective,
    robust_tune,
    sample_systems,
)
from .tuning.sweeping import (
    BestCell,
    SweepCheckpoint,
    SweepResult,
    best_cell,
    damping_grid,
    stack_gains,
    sweep,
)
from .tuning.tuner import TuneResult, tune

__all__ = [
    "ONE_FUNCTION_LOOPS",
    "add_xla_flags",
    "host_devices",
    "start_job",
    "in_job",
    "is_lead",
    "DAMPING_CASES",
    "DEFAULT_TRADES",
    "FOLLOWER_LAWS",
    "FORCE_SCHEMES",
    "LEADER_PRESET",
    "OPTIMIZERS",
    "RISKS",
    "SCHEMES",
    "SPREAD_GROUPS",
    "TERMS",
    "TRADED_TERMS",
    "Adam",
    "Arm",
    "LBFGS",
    "LevenbergMarquardt",
    "Optax",
    "BestCell",
    "Certificate",
    "CostWeights",
    "DualArm",
    "Evaluation",
    "Every",
    "Gains",
    "GradientCheck",
    "GradientWarning",
    "InitialState",
    "Measurement",
    "Objective",
    "ParetoFront",
    "ParetoPoint",
    "Payload",
    "PlantReport",
    "PoleReport",
    "Reduced",
    "RobustObjective",
    "RunningCost",
    "Sample",
    "Scenario",
    "SweepCheckpoint",
    "SweepResult",
    "Trajectory",
    "TuneCheckpoint",
    "TuneResult",
    "__version__",
    "closed_loop_field",
    "contact_jacobian",
    "contact_offset",
    "contact_wrench",
    "cost",
    "cost_residuals",
    "cost_terms",
    "damping_fields",
    "damping_grid",
    "evaluate_on_plants",
    "follower_dynamics",
    "follower_law",
    "gradient_check",
    "force_position_threshold",
    "implied_damping",
    "initial_state",
    "joint_positions",
    "leader_dynamics",
    "load_checkpoint",
    "noise_draws",
    "objective",
    "paper_gains",
    "paper_scenario",
    "paper_system",
    "pareto_front",
    "pose_jacobian",
    "pose_jdot_qdot",
    "reduce_rollout",
    "risk_measure",
    "robust_objective",
    "robust_tune",
    "rollout",
    "sample_systems",
    "save_checkpoint",
    "saturate",
    "SATURATION_KNEE",
    "stack_gains",
    "best_cell",
    "certify",
    "sweep",
    "total_energy",
    "trajectory_metrics",
    "pole_report",
    "rk4_growth",
    "tune",
    "use_compilation_cache",
    "weighted_sum",
]
