"""Tests of the RANSAC bindings: synthetic problems with known models, and bad input."""

import math

import numpy as np
import pytest

import badet
from badet import ransac


def random_homography(rng):
    corners = np.array([[0.0, 0.0], [640.0, 0.0], [640.0, 480.0], [0.0, 480.0]])
    moved = corners + rng.uniform(-80, 80, size=(4, 2))
    rows = []
    for (x, y), (u, v) in zip(corners, moved):
        rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    h = np.linalg.svd(np.array(rows))[2][-1]
    H = h.reshape(3, 3)
    return H / H[2, 2]


def apply_h(H, x):
    p = np.c_[x, np.ones(len(x))] @ H.T
    return p[:, :2] / p[:, 2:]


def with_outliers(rng, x2, ratio):
    x2 = x2.copy()
    k = int(round(ratio * len(x2)))
    x2[:k] = rng.uniform([0, 0], [640, 480], size=(k, 2))
    truth = np.ones(len(x2), dtype=bool)
    truth[:k] = False
    return x2, truth


def test_find_homography_recovers_the_model_and_the_inliers():
    rng = np.random.default_rng(1)
    H = random_homography(rng)
    x1 = rng.uniform([0, 0], [640, 480], size=(300, 2))
    clean = apply_h(H, x1)
    x2, truth = with_outliers(rng, clean + rng.normal(0, 0.5, clean.shape), 0.5)
    Hest, mask, stats = ransac.find_homography(x1, x2, threshold=3.0, return_stats=True)
    assert Hest.shape == (3, 3) and mask.dtype == np.bool_ and mask.shape == (300,)
    err = np.linalg.norm(apply_h(Hest, x1[truth]) - clean[truth], axis=1).mean()
    assert err < 0.3
    assert (mask & truth).sum() >= 0.95 * truth.sum()
    assert (mask & ~truth).sum() <= 3
    assert stats["status"] == "success" and stats["num_inliers"] == mask.sum()
    # Deterministic for a seed.
    H2, mask2 = ransac.find_homography(x1, x2, threshold=3.0)
    np.testing.assert_array_equal(Hest, H2)
    np.testing.assert_array_equal(mask, mask2)


def look_at_scene(rng, n):
    w = rng.uniform(-0.2, 0.2, 3)
    angle = np.linalg.norm(w)
    k = w / angle
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + math.sin(angle) * Kx + (1 - math.cos(angle)) * Kx @ Kx
    t = np.array([1.0, rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)])
    t /= np.linalg.norm(t)
    P = np.c_[rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(4, 12, n)]
    Q = P @ R.T + t
    return R, t, P, Q


K = np.array([[700.0, 0.0, 320.0], [0.0, 700.0, 240.0], [0.0, 0.0, 1.0]])


def project(X):
    p = X @ K.T
    return p[:, :2] / p[:, 2:]


def test_find_fundamental_and_essential_on_a_calibrated_pair():
    rng = np.random.default_rng(2)
    R, t, P, Q = look_at_scene(rng, 300)
    x1 = project(P) + rng.normal(0, 0.5, (300, 2))
    x2c = project(Q)
    x2, truth = with_outliers(rng, x2c + rng.normal(0, 0.5, x2c.shape), 0.5)
    F, mask = ransac.find_fundamental(x1, x2, threshold=2.0)
    assert abs(np.linalg.det(F)) < 1e-12
    # Epipolar constraint on the noise-free inliers, in pixels (distance to the epipolar line).
    a = np.c_[project(P), np.ones(300)][truth]
    b = np.c_[x2c, np.ones(300)][truth]
    lines = a @ F.T
    d = np.abs(np.sum(b * lines, axis=1)) / np.linalg.norm(lines[:, :2], axis=1)
    assert d.mean() < 0.5
    assert (mask & truth).sum() >= 0.9 * truth.sum()

    E, Rest, test, mask_e = ransac.find_essential(x1, x2, K, threshold=1.5)
    angle = math.degrees(math.acos(np.clip((np.trace(Rest.T @ R) - 1) / 2, -1, 1)))
    # One pair: within a few tenths of a degree (the 0.1 degree target is a mean over pairs,
    # checked against an oracle in tests/test_ransac.cpp).
    assert angle < 0.3
    assert math.degrees(math.acos(np.clip(test @ t, -1, 1))) < 2.0
    tx = np.array([[0, -test[2], test[1]], [test[2], 0, -test[0]], [-test[1], test[0], 0]])
    np.testing.assert_allclose(E, tx @ Rest, atol=1e-12)
    assert (mask_e & truth).sum() >= 0.95 * truth.sum()


def test_find_essential_upright_returns_a_rotation_about_y():
    rng = np.random.default_rng(5)
    yaw = 0.15
    R = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
    t = np.array([1.0, 0.1, -0.2])
    t /= np.linalg.norm(t)
    P = np.c_[rng.uniform(-4, 4, 200), rng.uniform(-3, 3, 200), rng.uniform(4, 12, 200)]
    Q = P @ R.T + t
    x1 = project(P) + rng.normal(0, 0.5, (200, 2))
    x2, truth = with_outliers(rng, project(Q) + rng.normal(0, 0.5, (200, 2)), 0.5)
    E, Rest, test, mask, stats = ransac.find_essential(x1, x2, K, threshold=1.5, upright=True, return_stats=True)
    _, _, _, _, stats5 = ransac.find_essential(x1, x2, K, threshold=1.5, return_stats=True)
    np.testing.assert_allclose(Rest[:, 1], [0, 1, 0], atol=1e-12)
    assert abs(math.atan2(Rest[0, 2], Rest[0, 0]) - yaw) < math.radians(0.3)
    assert math.degrees(math.acos(np.clip(test @ t, -1, 1))) < 2.0
    assert (mask & truth).sum() >= 0.95 * truth.sum()
    assert stats["iterations"] < stats5["iterations"]


def test_prosac_quality_and_magsac_scoring_are_accepted():
    rng = np.random.default_rng(3)
    H = random_homography(rng)
    x1 = rng.uniform([0, 0], [640, 480], size=(200, 2))
    x2, truth = with_outliers(rng, apply_h(H, x1), 0.6)
    quality = rng.normal(size=200) + 2.0 * truth
    Hest, mask = ransac.find_homography(x1, x2, quality=quality, scoring="magsac")
    assert np.linalg.norm(apply_h(Hest, x1[truth]) - x2[truth], axis=1).max() < 1e-6
    assert (mask == truth).all()


def test_default_scoring_is_each_estimators_own():
    rng = np.random.default_rng(5)
    H = random_homography(rng)
    x1 = rng.uniform([0, 0], [640, 480], size=(100, 2))
    x2, _ = with_outliers(rng, apply_h(H, x1), 0.3)
    assert ransac.find_homography(x1, x2, return_stats=True)[2]["scoring"] == "msac"
    assert ransac.find_fundamental(x1, x2, return_stats=True)[2]["scoring"] == "magsac"
    assert ransac.find_fundamental(x1, x2, scoring="msac", return_stats=True)[2]["scoring"] == "msac"
    assert ransac.find_homography(x1, x2, scoring="auto", return_stats=True)[2]["scoring"] == "msac"


def test_degenerate_input_gives_a_status():
    x = np.c_[np.arange(50.0), 2.0 * np.arange(50.0)]
    H, mask, stats = ransac.find_homography(x, x + 1.0, return_stats=True)
    assert H is None and not mask.any() and stats["status"] == "degenerate_data"
    assert stats["iterations"] == 0
    F, mask = ransac.find_fundamental(x[:5], x[:5])
    assert F is None and mask.shape == (5,)
    E, R, t, mask, stats = ransac.find_essential(x[:3], x[:3], K, return_stats=True)
    assert E is None and R is None and t is None and stats["status"] == "too_few_data"


def test_bad_input_raises_value_error_naming_the_argument():
    x = np.zeros((10, 2))
    with pytest.raises(ValueError, match="x1"):
        ransac.find_homography(np.zeros((10, 3)), x)
    with pytest.raises(ValueError, match="float64"):
        ransac.find_homography(x.astype(np.float32), x)
    with pytest.raises(ValueError, match="same number of rows"):
        ransac.find_fundamental(x, np.zeros((9, 2)))
    bad = x.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"x2\[4\]"):
        ransac.find_fundamental(x, bad)
    with pytest.raises(ValueError, match="threshold"):
        ransac.find_homography(x, x, threshold=-1.0)
    with pytest.raises(ValueError, match="scoring"):
        ransac.find_homography(x, x, scoring="lmeds")
    with pytest.raises(ValueError, match="quality"):
        ransac.find_homography(x, x, quality=np.ones(3))
    with pytest.raises(ValueError, match="K1"):
        ransac.find_essential(x, x, np.eye(3) * [1, 1, 2])
    with pytest.raises(TypeError):
        ransac.find_homography(x, x, treshold=1.0)


def test_package_exposes_the_submodule():
    assert badet.ransac.find_homography is ransac.find_homography
    assert "ransac" in badet.__all__
