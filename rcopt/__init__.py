"""rcopt: design, verify and deploy repetitive (iterative learning) control of robot manipulators.

rcopt implements, corrects and extends Wang et al. (2021), *Repetitive Control Scheme of Robotic
Manipulators Based on Improved B-Spline Function* ([1] in the docstrings), following the working
formulation in the project's ERRATA.
"""

from __future__ import annotations

from rcopt.dynamics import ArmParameters, PlanarArm, planar_arm
from rcopt.errors import (
    CompilerNotFoundError,
    DivergenceError,
    InputError,
    OutputExistsError,
    ProblemFileError,
    RcoptError,
    SolverError,
)
from rcopt.splines import (
    SymbolicTrajectory,
    Trajectory,
    TrajectoryMetrics,
    TrajectorySamples,
    interpolate,
    interpolate_symbolic,
    trajectory_metrics,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "planar_arm",
    "PlanarArm",
    "ArmParameters",
    "RcoptError",
    "InputError",
    "ProblemFileError",
    "SolverError",
    "DivergenceError",
    "CompilerNotFoundError",
    "OutputExistsError",
    "interpolate",
    "interpolate_symbolic",
    "trajectory_metrics",
    "Trajectory",
    "TrajectorySamples",
    "SymbolicTrajectory",
    "TrajectoryMetrics",
]
