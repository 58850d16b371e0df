"""Tests of the features bindings: matching, track building, the loss and its gradient, the
ground-truth correspondences and the descriptor, with hand-worked values and bad input."""

import math

import numpy as np
import pytest

from badet import features


def unit_rows(rng, n, c):
    x = rng.normal(size=(n, c))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_match_features_finds_a_permutation_and_softmax_by_hand():
    rng = np.random.default_rng(1)
    a = unit_rows(rng, 40, 16)
    perm = rng.permutation(40)
    b = np.empty_like(a)
    b[perm] = a
    m = features.match_features(a, b, k=0)
    assert len(m["cell_a"]) == 40
    assert np.all(perm[m["cell_a"]] == m["cell_b"])
    assert np.all(np.diff(m["similarity"]) <= 1e-6)
    # Probability is the softmax of C[i, :] / T at the match.
    C = a @ b.T
    i, j = m["cell_a"][0], m["cell_b"][0]
    p = np.exp(C[i] / 0.1 - np.max(C[i] / 0.1))
    assert m["probability"][0] == pytest.approx(p[j] / p.sum(), rel=1e-4)
    assert len(features.match_features(a, b, k=5)["cell_a"]) == 5
    with pytest.raises(ValueError, match="b"):
        features.match_features(a, b[:, :3])
    with pytest.raises(ValueError, match="k must be"):
        features.match_features(a, b, k=-1)


def test_build_feature_tracks_hand_worked():
    edges = np.array([[0, 0, 1, 0], [1, 0, 2, 0], [0, 1, 2, 0], [0, 1, 1, 1]])
    weights = np.array([0.9, 0.8, 0.7, 0.6])
    out = features.build_feature_tracks([2, 2, 2], edges, weights)
    tracks = out["tracks"]
    assert len(tracks) == 2
    assert tracks[0].tolist() == [[0, 0], [1, 0], [2, 0]]
    assert tracks[1].tolist() == [[0, 1], [1, 1]]
    assert out["stats"]["edges_conflicting"] == 1
    assert out["stats"]["mean_length"] == pytest.approx(2.5)
    with pytest.raises(ValueError, match="edges"):
        features.build_feature_tracks([2, 2], np.array([[0, 5, 1, 0]]), np.array([1.0]))
    with pytest.raises(ValueError, match="weights"):
        features.build_feature_tracks([2, 2], edges[:1], np.array([1.0, 2.0]))


def test_correspondence_loss_and_gradient_against_finite_differences():
    rng = np.random.default_rng(2)
    C = rng.normal(size=(5, 7)) * 2
    target = np.array([0, 6, -1, 3, 3])
    loss, grad, valid = features.correspondence_loss(C, target)
    assert valid == 4
    rows = target >= 0
    lse = np.log(np.exp(C).sum(axis=1))
    assert loss == pytest.approx(np.sum(lse[rows] - C[rows, target[rows]]))
    h = 1e-6
    for i in range(5):
        for j in range(7):
            Cp, Cm = C.copy(), C.copy()
            Cp[i, j] += h
            Cm[i, j] -= h
            fd = (features.correspondence_loss(Cp, target)[0] - features.correspondence_loss(Cm, target)[0]) / (2 * h)
            assert grad[i, j] == pytest.approx(fd, abs=1e-6)
    assert features.correspondence_loss(np.zeros((1, 4)), np.array([2]))[0] == pytest.approx(math.log(4))
    with pytest.raises(ValueError, match="target"):
        features.correspondence_loss(C, np.array([0, 1]))
    with pytest.raises(ValueError):
        features.correspondence_loss(C, np.array([0, 7, 0, 0, 0]))


def test_ground_truth_correspondences_identity_and_invalid_depth():
    K = np.array([[700.0, 0, 320], [0, 700, 240], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = [0.3, 0.1, 12.0]
    box = np.array([280.0, 200, 360, 260])
    depth = np.full(6 * 8, 12.0)
    depth[5] = np.nan
    t = features.ground_truth_correspondences(box, 6, 8, box, 6, 8, K, T, T, depth)
    expected = np.arange(48)
    expected[5] = -1
    assert t.tolist() == expected.tolist()
    with pytest.raises(ValueError, match="depth_a"):
        features.ground_truth_correspondences(box, 6, 8, box, 6, 8, K, T, T, depth[:3])
    bad = T.copy()
    bad[3, 3] = 2
    with pytest.raises(ValueError, match="T_cam_obj_b"):
        features.ground_truth_correspondences(box, 6, 8, box, 6, 8, K, T, bad, depth)


def test_dense_descriptor_unit_rows_and_matches_itself():
    rng = np.random.default_rng(3)
    img = rng.uniform(size=(80, 120))
    box = np.array([20.0, 15, 100, 65])
    d = features.dense_descriptor(img, box, 8, 12)
    assert d.shape == (96, 136)
    assert np.allclose(np.linalg.norm(d, axis=1), 1, atol=1e-5)
    m = features.match_features(d, d, k=0)
    assert np.all(m["cell_a"] == m["cell_b"])
    centers = features.cell_centers(box, 8, 12)
    assert centers[0] == pytest.approx([20 + 80 / 24, 15 + 50 / 16])
    with pytest.raises(ValueError, match="box"):
        features.dense_descriptor(img, np.array([20.0, 15, 10, 65]), 8, 12)
    with pytest.raises(ValueError, match="image"):
        features.dense_descriptor(img[0], box, 8, 12)


def test_roi_features_speak_the_detector_interface():
    # Float32 images (what the pipeline hands a detector) are taken; the features come as
    # (M, C, H, W) float32 over the boxes clipped to the image, equal to dense_descriptor's rows.
    rng = np.random.default_rng(1)
    image = rng.uniform(size=(60, 80)).astype(np.float32)
    boxes = np.array([[10.0, 5.0, 50.0, 35.0], [-20.0, 30.0, 30.0, 75.0]])
    r = features.roi_features(image, boxes, 6, 8)
    f, pooled = r["features"], r["boxes2d"]
    assert f.dtype == np.float32 and f.shape == (2, 136, 6, 8)
    np.testing.assert_array_equal(pooled, [[10.0, 5.0, 50.0, 35.0], [0.0, 30.0, 30.0, 60.0]])
    for i in range(2):
        rows = features.dense_descriptor(image, pooled[i], 6, 8)
        np.testing.assert_allclose(f[i].reshape(136, -1).T, rows, rtol=0, atol=1e-7)
        np.testing.assert_allclose(features.dense_descriptor(image.astype(np.float64), pooled[i], 6, 8), rows)
    with pytest.raises(ValueError, match="dtype float32 or float64"):
        features.roi_features((image * 255).astype(np.uint8), boxes)
    with pytest.raises(ValueError, match="dtype float32 or float64"):
        features.dense_descriptor((image * 255).astype(np.uint8), boxes[0], 6, 8)
    with pytest.raises(ValueError, match=r"boxes2d: expected shape \(M, 4\)"):
        features.roi_features(image, boxes[:, :3])
    with pytest.raises(ValueError, match=r"boxes2d\[1\]: .*x1 must be finite"):
        features.roi_features(image, np.array([[0.0, 0, 5, 5], [np.nan, 0, 5, 5]]))
    with pytest.raises(ValueError, match="image: must be finite"):
        features.roi_features(np.full((10, 10), np.nan, np.float32), boxes)
    assert features.roi_features(image, np.zeros((0, 4)))["features"].shape == (0, 136, 12, 16)
