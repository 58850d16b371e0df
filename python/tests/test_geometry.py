"""Tests of the geometry bindings: values against independent numpy computations, and bad input."""

import math

import numpy as np
import pytest

import badet


def rot_y(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def expm(A, terms=40):
    """Matrix exponential by scaling and squaring of the Taylor series (independent oracle)."""
    k = max(0, int(math.ceil(math.log2(max(np.abs(A).sum(), 1e-300)))) + 1)
    B = A / 2.0**k
    out = np.eye(A.shape[0])
    term = np.eye(A.shape[0])
    for i in range(1, terms):
        term = term @ B / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


def test_box_corners_match_rotation_and_centre():
    b = badet.Box3D(1.0, 1.5, 20.0, 4.0, 1.8, 1.5, 0.3)
    c = b.corners()
    assert c.shape == (3, 8)
    expected_centre = np.array([1.0, 1.5, 20.0])
    np.testing.assert_allclose(c.mean(axis=1), expected_centre, atol=1e-12)
    # Every corner, taken back into the object frame, sits at (+-l/2, +-h/2, +-w/2).
    local = rot_y(0.3).T @ (c - expected_centre[:, None])
    np.testing.assert_allclose(np.abs(local), np.array([[2.0], [0.75], [0.9]]) * np.ones((1, 8)), atol=1e-12)
    assert b.volume() == pytest.approx(4.0 * 1.8 * 1.5)


def test_box_from_kitti_bottom_centre():
    b = badet.Box3D.from_kitti(h=1.5, w=1.8, l=4.0, x=1.0, y=1.6, z=20.0, ry=0.2)
    np.testing.assert_allclose(b.center, [1.0, 1.6 - 0.75, 20.0])
    np.testing.assert_allclose(b.to_array(), [1.0, 0.85, 20.0, 4.0, 1.8, 1.5, 0.2])


def test_iou_of_axis_aligned_boxes_matches_hand_value():
    a = np.array([0.0, 0.0, 10.0, 4.0, 2.0, 1.5, 0.0])
    b = a.copy()
    b[0] += 1.0  # shift along the length (x): overlap 3 x 2 x 1.5
    inter = 3.0 * 2.0 * 1.5
    union = 2 * 4.0 * 2.0 * 1.5 - inter
    assert badet.iou_3d(a, b) == pytest.approx(inter / union)
    assert badet.iou_bev(a, b) == pytest.approx(6.0 / 10.0)
    assert badet.iou_3d(badet.Box3D.from_array(a), badet.Box3D.from_array(b)) == pytest.approx(inter / union)
    # GIoU: the hull is 5 x 2, the union extent 1.5 high.
    hull = 5.0 * 2.0 * 1.5
    assert badet.giou_3d(a, b) == pytest.approx(inter / union - (hull - union) / hull)


def test_pairwise_matches_single_pair_calls():
    rng = np.random.default_rng(3)
    n, m = 6, 5
    A = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(0, 1, n), rng.uniform(10, 14, n),
                         rng.uniform(3, 5, n), rng.uniform(1.5, 2, n), rng.uniform(1.4, 1.8, n),
                         rng.uniform(-math.pi, math.pi, n)])
    B = A[:m] + rng.normal(0, 0.3, (m, 7))
    for metric, f in [("iou_3d", badet.iou_3d), ("giou_3d", badet.giou_3d), ("iou_bev", badet.iou_bev)]:
        M = badet.pairwise_iou(A, B, metric=metric)
        assert M.shape == (n, m)
        for i in range(n):
            for j in range(m):
                assert M[i, j] == pytest.approx(f(A[i], B[j]), abs=1e-12)
    assert badet.pairwise_iou(A, np.zeros((0, 7))).shape == (n, 0)


def test_se3_exp_log_against_matrix_exponential():
    rng = np.random.default_rng(5)
    xi = np.vstack([np.zeros(6), 1e-9 * rng.normal(size=6), rng.normal(size=(20, 6))])
    T = badet.se3_exp(xi)
    assert T.shape == (len(xi), 4, 4)
    for k in range(len(xi)):
        X = np.zeros((4, 4))
        X[:3, :3] = hat(xi[k, 3:])
        X[:3, 3] = xi[k, :3]
        np.testing.assert_allclose(T[k], expm(X), atol=1e-10)
    back = badet.se3_log(T)
    # Rotation angles of normal(0, 1) vectors stay below pi here, so log inverts exp.
    assert np.all(np.linalg.norm(xi[:, 3:], axis=1) < math.pi)
    np.testing.assert_allclose(back, xi, atol=1e-9)
    np.testing.assert_allclose(badet.se3_log(badet.se3_exp(xi[3])), xi[3], atol=1e-10)
    assert badet.se3_exp(xi[3]).shape == (4, 4)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: badet.Box3D(0, 0, 10, -1.0, 2, 1.5, 0), "l"),
        (lambda: badet.Box3D(0, float("nan"), 10, 4, 2, 1.5, 0), "center"),
        (lambda: badet.Box3D(0, 0, 10, 4, 2, float("inf"), 0), "h"),
        (lambda: badet.iou_3d(np.zeros(6), np.zeros(7)), "a: expected shape (7,)"),
        (lambda: badet.iou_3d(np.ones(7, dtype=np.float32), np.ones(7)), "float64"),
        (lambda: badet.pairwise_iou(np.ones((3, 6)), np.ones((2, 7))), "a: expected shape (N, 7)"),
        (lambda: badet.pairwise_iou(np.ones((3, 7)), np.ones((2, 7)), metric="iou_4d"), "unknown name"),
        (lambda: badet.pairwise_iou(np.array([[0, 0, 10, 4, 0, 1, 0.0]]), np.ones((1, 7))), "a[0].w"),
        (lambda: badet.se3_exp(np.zeros(5)), "xi: expected shape"),
        (lambda: badet.se3_exp(np.array([0, 0, 0, float("nan"), 0, 0])), "finite"),
        (lambda: badet.se3_log(np.ones((4, 4))), "last row"),
        (lambda: badet.se3_log(np.diag([1.0, 2.0, 1.0, 1.0])), "orthonormal"),
        (lambda: badet.se3_log(np.diag([1.0, 1.0, -1.0, 1.0])), "determinant"),
        (lambda: badet.se3_log(np.eye(3)), "T: expected shape"),
    ],
)
def test_bad_input_raises_value_error(call, message):
    with pytest.raises(ValueError) as info:
        call()
    assert message in str(info.value)


def test_non_contiguous_input_is_accepted():
    storage = np.zeros((4, 14))
    storage[:, ::2] = np.array([0.0, 0.0, 10.0, 4.0, 2.0, 1.5, 0.0])
    A = storage[:, ::2]
    assert not A.flags.c_contiguous
    M = badet.pairwise_iou(A, A)
    np.testing.assert_allclose(np.diag(M), np.ones(4), atol=1e-12)
