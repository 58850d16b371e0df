"""badet: geometry and optimisation for 3D video object detection (BA-Det).

Boxes are (x, y, z, l, w, h, yaw) in the camera frame (x right, y down, z forward), with
(x, y, z) the geometric centre and yaw about the camera y axis; see docs/conventions.md.
Areas: ``badet.ransac``, ``badet.solver``, ``badet.tracking``, ``badet.sim``, ``badet.evaluation``,
``badet.features``, ``badet.oba``, ``badet.Pipeline`` and ``badet.batch`` (many sequences on a
thread pool).
"""

from ._core import Box3D, giou_3d, iou_3d, iou_bev, pairwise_iou, se3_exp, se3_log
from . import batch, evaluation, features, oba, pipeline, ransac, sim, solver, tracking
from .pipeline import Pipeline
from .tracking import Tracker

__all__ = [
    "Box3D",
    "Pipeline",
    "Tracker",
    "batch",
    "evaluation",
    "features",
    "giou_3d",
    "iou_3d",
    "iou_bev",
    "oba",
    "pairwise_iou",
    "pipeline",
    "ransac",
    "se3_exp",
    "se3_log",
    "sim",
    "solver",
    "tracking",
]
__version__ = "0.1.0"
