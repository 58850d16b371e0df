"""The BA-Det pipeline with a Python detector (see docs/pipeline.md).

``Pipeline(detector, camera=(fx, fy, cx, cy), **options)`` runs 3D tracking, dense matching with
RANSAC, feature tracks, object-centric bundle adjustment, rescoring and interpolation around any
object with two methods::

    detect(index, image, T_world_cam) -> {"boxes3d": (N, 7), "boxes2d": (N, 4), "scores": (N,),
                                          "classes": (N,) optional, "sigma": (N, 7) optional}
    roi_features(index, image, boxes2d) -> (M, C, H, W) array, one RoI per box, or
                                           {"features": (M, C, H, W), "boxes2d": (M, 4)}

The dict form says which boxes the features were pooled on (for example the boxes clipped to the
image); the array form means the given boxes. Feature rows need not be unit vectors: the pipeline
L2-normalises every cell's C channels before matching. A PyTorch model fits by converting its
outputs with ``.detach().cpu().numpy()``. ``push(image, T_world_cam)`` processes the next frame
(image: (H, W) float32 or float64, grey values in [0, 1]) and returns the online output (boxes of
frame t - delay); ``finish()`` returns every stage of the paper's ablation. Unknown option names
raise ValueError.

``ReferenceDetector(boxes, rows=12, cols=16)`` is the reference binding of that interface: its
detections come from ``boxes`` (any callable with ``detect``'s signature, or a list of ``detect``
dicts indexed by frame) and its RoI features are badet's dense descriptor
(``badet.features.roi_features``), the same as the C++ ``badet::ReferenceDetector``.
"""

from ._core import Pipeline
from ._core import features as _features


class ReferenceDetector:
    """A detector for ``Pipeline``: given boxes, dense-descriptor RoI features from the image.

    ``boxes``: a callable ``(index, image, T_world_cam) -> dict`` (the ``detect`` contract) or a
    sequence of such dicts, one per frame. ``rows`` x ``cols``: the RoI grid; ``radius_cells``,
    ``radius_px`` and ``normalization`` are the descriptor's options (``badet.features.roi_features``).
    The pipeline must be given images (``push(image)``): the features come from pixels.
    """

    def __init__(self, boxes, rows=12, cols=16, *, radius_cells=2.5, radius_px=0.0, normalization="per_point"):
        if not callable(boxes) and not hasattr(boxes, "__getitem__"):
            raise ValueError("boxes: expected a callable (index, image, T_world_cam) -> dict or a sequence of dicts")
        if int(rows) < 1 or int(cols) < 1:
            raise ValueError("rows and cols must be >= 1")
        self.boxes = boxes
        self.rows, self.cols = int(rows), int(cols)
        self.descriptor = {"radius_cells": radius_cells, "radius_px": radius_px, "normalization": normalization}

    def detect(self, index, image, T_world_cam):
        """The frame's detections: ``boxes(index, image, T_world_cam)``, or ``boxes[index]``."""
        if callable(self.boxes):
            return self.boxes(index, image, T_world_cam)
        return self.boxes[index]

    def roi_features(self, index, image, boxes2d):
        """``badet.features.roi_features`` of the frame's image: the dense descriptor on a rows x cols
        grid over each box clipped to the image, as ``{"features": (M, 136, rows, cols), "boxes2d"}``."""
        if image is None:
            raise ValueError("ReferenceDetector.roi_features: needs the frame's image (push(image))")
        return _features.roi_features(image, boxes2d, self.rows, self.cols, **self.descriptor)


__all__ = ["Pipeline", "ReferenceDetector"]
