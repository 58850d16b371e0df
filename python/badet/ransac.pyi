from typing import Any, Dict, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Matrix = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]

def find_homography(
    x1: ArrayLike,
    x2: ArrayLike,
    *,
    threshold: float = 3.0,
    confidence: float = 0.999,
    min_iterations: int = 0,
    max_iterations: int = 10000,
    scoring: str = "msac",
    local_optimization: bool = True,
    seed: int = 0,
    quality: Optional[ArrayLike] = None,
    return_stats: bool = False,
) -> Union[Tuple[Optional[Matrix], Mask], Tuple[Optional[Matrix], Mask, Dict[str, Any]]]: ...
def find_fundamental(
    x1: ArrayLike,
    x2: ArrayLike,
    *,
    threshold: float = 3.0,
    confidence: float = 0.999,
    min_iterations: int = 0,
    max_iterations: int = 10000,
    scoring: str = "msac",
    local_optimization: bool = True,
    seed: int = 0,
    quality: Optional[ArrayLike] = None,
    return_stats: bool = False,
) -> Union[Tuple[Optional[Matrix], Mask], Tuple[Optional[Matrix], Mask, Dict[str, Any]]]: ...
def find_essential(
    x1: ArrayLike,
    x2: ArrayLike,
    K1: ArrayLike,
    K2: Optional[ArrayLike] = None,
    *,
    threshold: float = 1.0,
    confidence: float = 0.999,
    min_iterations: int = 0,
    max_iterations: int = 10000,
    scoring: str = "msac",
    local_optimization: bool = True,
    seed: int = 0,
    quality: Optional[ArrayLike] = None,
    return_stats: bool = False,
    upright: bool = False,
) -> Union[
    Tuple[Optional[Matrix], Optional[Matrix], Optional[Matrix], Mask],
    Tuple[Optional[Matrix], Optional[Matrix], Optional[Matrix], Mask, Dict[str, Any]],
]: ...
