"""Levenberg-Marquardt least squares: `least_squares` over a Python residual function, `solve_bal`."""

from ._core import solver as _solver

least_squares = _solver.least_squares
solve_bal = _solver.solve_bal

__all__ = ["least_squares", "solve_bal"]
