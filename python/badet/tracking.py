"""3D multi-object tracking and its KITTI evaluation (see docs/tracking.md).

``Tracker(options)`` tracks (N, 7) boxes (x, y, z, l, w, h, yaw; camera frame, geometric centre)
frame by frame; ``update`` returns the track id of each detection (-1 where none is reported).
The KITTI readers return dicts of numpy arrays; the evaluators take lists of label and result
files and return dicts (CLEAR MOT, sAMOTA and HOTA); ``evaluate_hota`` takes sequences in TrackEval's
form. ``Tracker(preset="ab3dmot")`` is AB3DMOT v1's tracker. Unknown option names raise ValueError.
"""

from ._core import (
    Tracker,
    evaluate_clear_mot,
    evaluate_hota,
    evaluate_kitti_mot,
    linear_assignment,
    read_kitti_detections,
    read_kitti_labels,
    read_kitti_tracking_results,
    write_kitti_tracking_results,
)

__all__ = [
    "Tracker",
    "evaluate_clear_mot",
    "evaluate_hota",
    "evaluate_kitti_mot",
    "linear_assignment",
    "read_kitti_detections",
    "read_kitti_labels",
    "read_kitti_tracking_results",
    "write_kitti_tracking_results",
]
