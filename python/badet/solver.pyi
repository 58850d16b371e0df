from typing import Any, Callable, Optional, Tuple

import numpy as np
import numpy.typing as npt

def least_squares(
    fun: Callable[[npt.NDArray[np.float64]], npt.ArrayLike],
    x0: npt.ArrayLike,
    jac: Optional[Callable[[npt.NDArray[np.float64]], npt.ArrayLike]] = None,
    *,
    loss: str = "trivial",
    loss_scale: float = 1.0,
    linear_solver: str = "dense_qr",
    max_iterations: int = 200,
    function_tolerance: float = 1e-6,
    gradient_tolerance: float = 1e-10,
    parameter_tolerance: float = 1e-8,
    bounds: Optional[Tuple[npt.ArrayLike, npt.ArrayLike]] = None,
) -> dict[str, Any]: ...
def solve_bal(
    path: str, *, linear_solver: str = "schur_dense", loss: str = "trivial", loss_scale: float = 1.0, max_iterations: int = 200
) -> dict[str, Any]: ...
