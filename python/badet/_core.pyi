# Stubs of badet._core, the compiled half of the package (private: import badet instead). Every
# name the extension defines is listed here; python/tests/test_package.py checks that against the
# module and that parameter names match the bindings. The submodules are typed by the public
# modules that re-export them (badet.features is badet._core.features, and so on).
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from . import batch as batch
from . import features as features
from . import oba as oba
from . import ransac as ransac
from . import solver as solver
from .evaluation import ApEvaluator as ApEvaluator
from .evaluation import interpolated_ap as interpolated_ap
from .pipeline import Pipeline as Pipeline
from .sim import generate_sequence as generate_sequence
from .sim import simulate_detections as simulate_detections
from .tracking import Tracker as Tracker
from .tracking import evaluate_clear_mot as evaluate_clear_mot
from .tracking import evaluate_hota as evaluate_hota
from .tracking import evaluate_kitti_mot as evaluate_kitti_mot
from .tracking import linear_assignment as linear_assignment
from .tracking import read_kitti_detections as read_kitti_detections
from .tracking import read_kitti_labels as read_kitti_labels
from .tracking import read_kitti_tracking_results as read_kitti_tracking_results
from .tracking import write_kitti_tracking_results as write_kitti_tracking_results

ArrayLike = npt.ArrayLike
BoxLike = Union["Box3D", ArrayLike]

class Box3D:
    def __init__(self, x: float, y: float, z: float, l: float, w: float, h: float, yaw: float) -> None: ...
    @staticmethod
    def from_kitti(h: float, w: float, l: float, x: float, y: float, z: float, ry: float) -> Box3D: ...
    @staticmethod
    def from_array(array: ArrayLike) -> Box3D: ...
    @property
    def center(self) -> npt.NDArray[np.float64]: ...
    @property
    def l(self) -> float: ...
    @property
    def w(self) -> float: ...
    @property
    def h(self) -> float: ...
    @property
    def yaw(self) -> float: ...
    def corners(self) -> npt.NDArray[np.float64]: ...
    def to_array(self) -> npt.NDArray[np.float64]: ...
    def volume(self) -> float: ...

def iou_3d(a: BoxLike, b: BoxLike) -> float: ...
def giou_3d(a: BoxLike, b: BoxLike) -> float: ...
def iou_bev(a: BoxLike, b: BoxLike) -> float: ...
def pairwise_iou(a: ArrayLike, b: ArrayLike, metric: str = "iou_3d") -> npt.NDArray[np.float64]: ...
def se3_exp(xi: ArrayLike) -> npt.NDArray[np.float64]: ...
def se3_log(T: ArrayLike) -> npt.NDArray[np.float64]: ...
