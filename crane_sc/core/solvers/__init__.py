"""Servo-constraint feedforward solvers (Sect. 3-4 of the paper), one module per formulation.

gc3 - generalized coordinates, projected index 3 (Eq. 21-26), the paper's real-time choice
rc3 - redundant coordinates, index 3 (Eq. 28-30), the paper's other real-time choice
gc5 - generalized coordinates, index 5 (Eq. 17-19), for comparison; unstable while hoisting
rc5 - redundant coordinates, index 5 (Eq. 13-15, 27), for comparison

The numbers a correct solver gives, and the traps (GC5 while hoisting, the time alignment of u): docs/numerics.md.
"""
from .base import FeedforwardSolution, ServoConstraintSolver, SolverDivergedError, SolverError, StepResult
from .gc3 import GC3Solver
from .gc5 import GC5Solver
from .rc3 import RC3Solver
from .rc5 import RC5Solver

__all__ = ["FORMULATIONS", "make_solver", "ServoConstraintSolver", "StepResult", "FeedforwardSolution",
           "SolverError", "SolverDivergedError", "GC3Solver", "GC5Solver", "RC3Solver", "RC5Solver"]

#: formulation name -> solver class
FORMULATIONS = {"gc3": GC3Solver, "rc3": RC3Solver, "gc5": GC5Solver, "rc5": RC5Solver}


def make_solver(formulation: str, params, dt: float, newton_max: int = 1, tol: float = 1e-9):
    """Solver for ``formulation`` in {'gc3', 'rc3', 'gc5', 'rc5'}."""
    try:
        cls = FORMULATIONS[formulation]
    except KeyError:
        raise ValueError(f"unknown formulation {formulation!r}; choose from {sorted(FORMULATIONS)}") from None
    return cls(params, dt, newton_max=newton_max, tol=tol)
