"""badet: geometry and optimisation for 3D video object detection (BA-Det).

Boxes are (x, y, z, l, w, h, yaw) in the camera frame (x right, y down, z forward), with
(x, y, z) the geometric centre and yaw about the camera y axis; see docs/conventions.md.
"""

from ._core import Box3D, giou_3d, iou_3d, iou_bev, pairwise_iou, se3_exp, se3_log
from . import ransac, solver, tracking
from .tracking import Tracker

__all__ = ["Box3D", "Tracker", "giou_3d", "iou_3d", "iou_bev", "pairwise_iou", "ransac", "se3_exp", "se3_log", "solver", "tracking"]
__version__ = "0.1.0"
