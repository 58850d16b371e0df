"""3D detection evaluation: AP and APH at 3D IoU 0.7 and 0.5 by distance band (see docs/sim.md).

``ApEvaluator()`` takes one frame at a time with ``add_frame(boxes, scores, gt_boxes, gt_ignore)``
((N, 7), (N,), (M, 7), (M,) arrays; camera frame) and ``result()`` returns a dict with, per band
([0, 30), [30, 50), [50, inf) m by default) and overall, AP and APH per threshold (fractions),
true / false positive counts and pose errors. The integration is KITTI's 40-point rule;
``interpolated_ap(recall, precision)`` applies it to a curve. Bad shapes raise ValueError.
"""

from ._core import ApEvaluator, interpolated_ap

__all__ = ["ApEvaluator", "interpolated_ap"]
