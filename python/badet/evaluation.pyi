from typing import Any, Dict, Optional, Sequence

import numpy.typing as npt

ArrayLike = npt.ArrayLike

class ApEvaluator:
    def __init__(
        self,
        iou_thresholds: Optional[Sequence[float]] = None,
        band_edges: Optional[Sequence[float]] = None,
        match_class: bool = False,
        recall_points: int = 40,
        pose_gate_abs: float = 2.0,
        pose_gate_rel: float = 0.1,
    ) -> None: ...
    def add_frame(
        self,
        boxes: ArrayLike,
        scores: ArrayLike,
        gt_boxes: ArrayLike,
        gt_ignore: Optional[ArrayLike] = None,
        classes: Optional[Sequence[str]] = None,
        gt_classes: Optional[Sequence[str]] = None,
    ) -> None: ...
    def result(self) -> Dict[str, Any]: ...
    def reset(self) -> None: ...

def interpolated_ap(recall: ArrayLike, precision: ArrayLike, recall_points: int = 40) -> float: ...
