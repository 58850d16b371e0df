"""Simulated driving video and the simulated monocular detector (see docs/sim.md).

``generate_sequence(seed)`` renders a deterministic sequence: images and depth as (F, H, W) float32
arrays (depth is z in metres, inf on sky), ego poses T_world_cam (F, 4, 4), and per frame a dict of
ground-truth boxes (N, 7) (x, y, z, l, w, h, yaw; camera and world frame), 2D boxes, visibility and
truncation. ``simulate_detections(seed)`` runs the SimulatedMonocularDetector on the same frames.
Unknown option names raise ValueError.
"""

from ._core import generate_sequence, simulate_detections

__all__ = ["generate_sequence", "simulate_detections"]
