"""Dense RoI matching, feature tracks and the featuremetric OBA loss (see docs/features.md).

``dense_descriptor(image, box, rows, cols)`` -> (rows * cols, 136) unit rows of the default
DAISY-style descriptor; ``roi_features(image, boxes2d, rows, cols)`` -> the same for many boxes in
the shapes of the pipeline's detector interface (dict of ``features`` (M, 136, rows, cols) float32
and the ``boxes2d`` pooled on, clipped to the image); images are (H, W) float32 or float64; ``cell_centers(box, rows, cols)`` -> (rows * cols, 2) pixels;
``match_features(a, b, k=50)`` -> dict of ``cell_a``, ``cell_b``, ``similarity``, ``probability``
(paper Eq. 5-6); ``build_feature_tracks(num_cells, edges, weights)`` -> dict with ``tracks``
(list of (L, 2) (frame, cell) arrays) and ``stats``; ``ground_truth_correspondences(...)`` ->
(rows_a * cols_a,) partner cells (-1 invalid); ``correspondence_loss(C, target)`` ->
``(loss, grad, num_valid)`` (paper Eq. 12). Arrays are float64 (indices int64); bad shapes or
values raise ValueError naming the argument.
"""

from ._core import features as _features

dense_descriptor = _features.dense_descriptor
roi_features = _features.roi_features
cell_centers = _features.cell_centers
match_features = _features.match_features
build_feature_tracks = _features.build_feature_tracks
ground_truth_correspondences = _features.ground_truth_correspondences
correspondence_loss = _features.correspondence_loss

__all__ = [
    "build_feature_tracks",
    "cell_centers",
    "correspondence_loss",
    "dense_descriptor",
    "ground_truth_correspondences",
    "match_features",
    "roi_features",
]
