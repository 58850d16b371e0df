"""The BA-Det pipeline with a Python detector (see docs/pipeline.md).

``Pipeline(detector, camera=(fx, fy, cx, cy), **options)`` runs 3D tracking, dense matching with
RANSAC, feature tracks, object-centric bundle adjustment, rescoring and interpolation around any
object with two methods::

    detect(index, image, T_world_cam) -> {"boxes3d": (N, 7), "boxes2d": (N, 4), "scores": (N,),
                                          "classes": (N,) optional, "sigma": (N, 7) optional}
    roi_features(index, image, boxes2d) -> (M, C, H, W) array, one RoI per box

A PyTorch model fits by converting its outputs with ``.detach().cpu().numpy()``. ``push(image,
T_world_cam)`` processes the next frame and returns the online output (boxes of frame t - delay);
``finish()`` returns every stage of the paper's ablation. Unknown option names raise ValueError.
"""

from ._core import Pipeline

__all__ = ["Pipeline"]
