from typing import Any, Dict, List, Optional

import numpy.typing as npt

ArrayLike = npt.ArrayLike

def solve_oba(
    detections: ArrayLike,
    frame: ArrayLike,
    keypoint: ArrayLike,
    px: ArrayLike,
    camera: ArrayLike,
    *,
    sigma: Optional[ArrayLike] = None,
    T_world_cam: Optional[ArrayLike] = None,
    weight: Optional[ArrayLike] = None,
    options: Optional[Dict[str, Any]] = None,
    **kwargs: Any,
) -> Dict[str, Any]: ...

__all__: List[str]
