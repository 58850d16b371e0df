from typing import Any, Dict, List, Sequence, Tuple

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

def dense_descriptor(
    image: ArrayLike,
    box: ArrayLike,
    rows: int,
    cols: int,
    *,
    radius_cells: float = 2.5,
    radius_px: float = 0.0,
    normalization: str = "per_point",
) -> FloatArray: ...
def roi_features(
    image: ArrayLike,
    boxes2d: ArrayLike,
    rows: int = 12,
    cols: int = 16,
    *,
    radius_cells: float = 2.5,
    radius_px: float = 0.0,
    normalization: str = "per_point",
) -> Dict[str, np.ndarray]: ...
def cell_centers(box: ArrayLike, rows: int, cols: int) -> FloatArray: ...
def match_features(
    a: ArrayLike,
    b: ArrayLike,
    *,
    k: int = 50,
    mutual: bool = True,
    min_similarity: float = 0.0,
    max_ratio: float = 1.0,
    temperature: float = 0.1,
) -> Dict[str, np.ndarray]: ...
def build_feature_tracks(
    num_cells: Sequence[int], edges: ArrayLike, weights: ArrayLike, *, min_length: int = 2
) -> Dict[str, Any]: ...
def ground_truth_correspondences(
    box_a: ArrayLike,
    rows_a: int,
    cols_a: int,
    box_b: ArrayLike,
    rows_b: int,
    cols_b: int,
    K: ArrayLike,
    T_cam_obj_a: ArrayLike,
    T_cam_obj_b: ArrayLike,
    depth_a: ArrayLike,
) -> IntArray: ...
def correspondence_loss(C: ArrayLike, target: ArrayLike) -> Tuple[float, FloatArray, int]: ...

__all__: List[str]
