import pathlib
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np
import numpy.typing as npt
import torch

from .pipeline import ReferenceDetector

ArrayLike = npt.ArrayLike

ROWS: int
COLS: int
SAMPLES_PER_CELL: int
MARGIN_CELLS: int
DEFAULT_WEIGHTS: pathlib.Path

def clip_roi_boxes(boxes2d: ArrayLike, width: float, height: float) -> npt.NDArray[np.float64]: ...
def crop_rois(image: ArrayLike, boxes2d: ArrayLike, rows: int = 12, cols: int = 16) -> torch.Tensor: ...

class RoiFeatureNet(torch.nn.Module):
    channels: int
    width: int
    def __init__(self, channels: int = 32, width: int = 24, fine: Sequence[int] = (8, 16)) -> None: ...
    def forward(self, patches: torch.Tensor) -> torch.Tensor: ...

class RoiFeatureExtractor(torch.nn.Module):
    rows: int
    cols: int
    channels: int
    def __init__(self, net: RoiFeatureNet, rows: int = 12, cols: int = 16) -> None: ...
    def forward(self, image: torch.Tensor, boxes2d: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]: ...
    def features_on_grid(self, image: torch.Tensor, boxes2d: torch.Tensor, rows: int, cols: int) -> Tuple[torch.Tensor, torch.Tensor]: ...

class FeaturemetricObaLoss(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor: ...
    @staticmethod
    def backward(ctx: Any, grad_output: torch.Tensor) -> Tuple[torch.Tensor, None]: ...

def export_extractor(net: RoiFeatureNet, path: str | pathlib.Path, rows: int = 12, cols: int = 16) -> None: ...
def load_extractor(path: str | pathlib.Path | None = None) -> torch.jit.ScriptModule: ...
def roi_features(extractor: Any, image: ArrayLike, boxes2d: ArrayLike, grid: Tuple[int, int] | None = None) -> Dict[str, np.ndarray]: ...

class LearnedDetector(ReferenceDetector):
    extractor: Any
    threads: int
    def __init__(self, boxes: Any, extractor: Any = None, *, threads: int = 1) -> None: ...
    def roi_features(self, index: int, image: npt.NDArray[np.float32] | None, boxes2d: npt.NDArray[np.float64]) -> Dict[str, np.ndarray]: ...

__all__: List[str]
