"""Object-centric bundle adjustment of one tracklet (see docs/oba.md).

``solve_oba(detections, frame, keypoint, px, camera, sigma=None, T_world_cam=None, weight=None,
options=None, **kwargs)`` refines (T, 7) first-stage boxes (x, y, z, l, w, h, yaw; camera frame,
geometric centre) with feature-track observations and returns a dict with the refined boxes and
a summary. Bad shapes, values or unknown option names raise ValueError.
"""

from ._core import oba as _oba

solve_oba = _oba.solve_oba

__all__ = ["solve_oba"]
