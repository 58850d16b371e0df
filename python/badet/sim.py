"""Simulated driving video and the simulated monocular detector (see docs/sim.md).

``generate_sequence(seed)`` renders a deterministic sequence: images and depth as (F, H, W) float32
arrays (depth is z in metres, inf on sky), ego poses T_world_cam (F, 4, 4), and per frame a dict of
ground-truth boxes (N, 7) (x, y, z, l, w, h, yaw; camera and world frame), 2D boxes, visibility and
truncation. ``simulate_detections(seed)`` runs the SimulatedMonocularDetector on the same frames;
``pipeline_detections(seed)`` gives those detections as the dicts a ``badet.Pipeline`` detector's
``detect`` returns. Unknown option names raise ValueError.
"""

import numpy as np

from ._core import generate_sequence, simulate_detections

# The class names simulate_detections reports, in the order of badet::ObjectClass, whose index is
# the class code of a detection dict's "classes".
CLASS_NAMES = ("car", "van", "truck", "pedestrian", "cyclist", "other")


def pipeline_detections(seed, *args, **kwargs):
    """``simulate_detections(seed, *args, **kwargs)`` as one ``detect`` dict per frame for
    ``badet.Pipeline`` (``{"boxes3d", "boxes2d", "scores", "sigma", "classes"}``, the classes as
    ``CLASS_NAMES`` indices), e.g. the boxes of ``badet.pipeline.ReferenceDetector``."""
    code = {name: k for k, name in enumerate(CLASS_NAMES)}
    return [{"boxes3d": d["boxes"], "boxes2d": d["box2d"], "scores": d["scores"], "sigma": d["sigma"],
             "classes": np.array([code[c] for c in d["cls"]], dtype=np.int64)}
            for d in simulate_detections(seed, *args, **kwargs)]


__all__ = ["CLASS_NAMES", "generate_sequence", "pipeline_detections", "simulate_detections"]
