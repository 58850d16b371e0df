"""Bindings against independent numpy computations on the same input: rotated-box IoU by polygon
clipping, the 40-point AP integral, and non-finite input rejected with the argument's name."""

import math
import pickle
import re

import numpy as np
import pytest

import badet


def footprint(box):
    """Bird's-eye-view corners (4, 2) in (x, z), counter-clockwise, of (x, y, z, l, w, h, yaw)."""
    x, _, z, l, w, _, yaw = box
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, s], [-s, c]])  # rot_y restricted to (x, z)
    local = np.array([[l, w], [-l, w], [-l, -w], [l, -w]]) / 2
    pts = local @ R.T + [x, z]
    area = 0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
    return pts if area > 0 else pts[::-1]


def clip(subject, clipper):
    """Sutherland-Hodgman: the part of convex polygon `subject` inside convex ccw `clipper`."""
    out = list(subject)
    for i in range(len(clipper)):
        a, b = clipper[i], clipper[(i + 1) % len(clipper)]
        inside = lambda p: (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0
        src, out = out, []
        for j in range(len(src)):
            p, q = src[j], src[(j + 1) % len(src)]
            if inside(q):
                if not inside(p):
                    out.append(intersect(p, q, a, b))
                out.append(q)
            elif inside(p):
                out.append(intersect(p, q, a, b))
        if not out:
            return []
    return out


def intersect(p, q, a, b):
    d1, d2 = q - p, b - a
    t = ((a[0] - p[0]) * d2[1] - (a[1] - p[1]) * d2[0]) / (d1[0] * d2[1] - d1[1] * d2[0])
    return p + t * d1


def polygon_area(pts):
    if len(pts) < 3:
        return 0.0
    p = np.array(pts)
    return 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def iou_numpy(a, b):
    """(BEV IoU, 3D IoU) of two boxes by clipping their footprints and overlapping heights."""
    inter_bev = polygon_area(clip(footprint(a), footprint(b)))
    area_a, area_b = a[3] * a[4], b[3] * b[4]
    bev = inter_bev / (area_a + area_b - inter_bev)
    dy = max(0.0, min(a[1] + a[5] / 2, b[1] + b[5] / 2) - max(a[1] - a[5] / 2, b[1] - b[5] / 2))
    inter = inter_bev * dy
    iou3 = inter / (area_a * a[5] + area_b * b[5] - inter)
    return bev, iou3


def random_boxes(rng, n):
    centre = rng.normal([0, 1, 20], [1.0, 0.3, 1.0], size=(n, 3))
    size = rng.uniform([3.0, 1.5, 1.3], [5.0, 2.0, 1.8], size=(n, 3))
    yaw = rng.uniform(-math.pi, math.pi, size=(n, 1))
    return np.hstack([centre, size, yaw])


def test_rotated_iou_matches_polygon_clipping():
    rng = np.random.default_rng(4)
    a, b = random_boxes(rng, 25), random_boxes(rng, 20)
    bev = badet.pairwise_iou(a, b, metric="iou_bev")
    iou3 = badet.pairwise_iou(a, b, metric="iou_3d")
    expected = np.array([[iou_numpy(x, y) for y in b] for x in a])
    assert (expected[..., 1] > 0.05).sum() > 20  # many overlapping pairs
    np.testing.assert_allclose(bev, expected[..., 0], atol=1e-9)
    np.testing.assert_allclose(iou3, expected[..., 1], atol=1e-9)
    for i in range(5):
        assert badet.iou_bev(a[i], b[i]) == pytest.approx(expected[i, i, 0], abs=1e-9)
        assert badet.iou_3d(a[i], b[i]) == pytest.approx(expected[i, i, 1], abs=1e-9)


def test_interpolated_ap_matches_the_40_point_rule():
    rng = np.random.default_rng(1)
    for _ in range(5):
        hits = rng.random(60) < 0.6
        recall = np.cumsum(hits) / 50.0
        precision = np.cumsum(hits) / np.arange(1, 61)
        expected = np.mean([precision[recall >= i / 40].max(initial=0.0) for i in range(1, 41)])
        assert badet.evaluation.interpolated_ap(recall, precision) == pytest.approx(expected, abs=1e-12)


def test_ap_evaluator_matches_greedy_matching_by_hand():
    """Greedy matching by score at 3D IoU 0.7 and 0.5, with the IoU from polygon clipping."""
    gt = np.array([[2.0, 1.0, 20.0, 4.0, 1.8, 1.5, 0.3]])
    dets = np.repeat(gt, 3, axis=0)
    dets[1, [0, 2]] += 1.0 * np.array([math.cos(0.3), -math.sin(0.3)])  # 1 m along the heading: IoU 3/5
    dets[2, 0] += 8.0  # a false positive
    scores = np.array([0.5, 0.9, 0.7])
    ious = [iou_numpy(d, gt[0])[1] for d in dets]
    assert 0.5 < ious[1] < 0.7
    ev = badet.evaluation.ApEvaluator()
    ev.add_frame(dets, scores, gt)
    r = ev.result()["overall"]
    # 0.7: the top-scored box misses, the third-ranked one hits -> precision 1/3 at recall 1.
    # 0.5: the top-scored box hits -> AP 1.
    assert r["ap"][0] == pytest.approx(1 / 3)
    assert r["ap"][1] == pytest.approx(1.0)
    assert r["tp"] == [1, 1] and r["fp"] == [2, 2]


NAN_BOX = np.array([[0.0, 1.0, np.nan, 4.0, 1.8, 1.5, 0.0]])
GOOD_BOX = np.array([[0.0, 1.0, 20.0, 4.0, 1.8, 1.5, 0.0]])


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: badet.pairwise_iou(NAN_BOX, GOOD_BOX), "a"),
        (lambda: badet.iou_3d(GOOD_BOX[0], NAN_BOX[0]), "b"),
        (lambda: badet.Tracker().update(NAN_BOX, np.ones(1)), "boxes: must be finite"),
        (lambda: badet.Tracker().update(GOOD_BOX, np.ones(1, dtype=np.float32)), "scores: expected dtype float64"),
        (lambda: badet.Tracker().update(GOOD_BOX, np.ones(2)), "scores"),
        (lambda: badet.evaluation.ApEvaluator().add_frame(NAN_BOX, np.ones(1), GOOD_BOX), "boxes: must be finite"),
        (lambda: badet.evaluation.ApEvaluator().add_frame(GOOD_BOX, np.ones(1), NAN_BOX), "gt_boxes: must be finite"),
        (lambda: badet.evaluation.ApEvaluator().add_frame(GOOD_BOX, np.ones((1, 1)), GOOD_BOX), "scores: expected shape"),
        (lambda: badet.evaluation.interpolated_ap(np.ones(3, dtype=np.float32), np.ones(3)), "recall: expected dtype"),
        (lambda: badet.tracking.linear_assignment(np.ones(3)), "cost: expected shape (N, M)"),
        (lambda: badet.features.cell_centers(np.array([0.0, 0.0, np.nan, 10.0]), 2, 2), "box"),
        (lambda: badet.features.match_features(np.ones((3, 4)), np.ones((3, 5))), "b"),
        (lambda: badet.features.correspondence_loss(np.full((2, 2), np.nan), np.zeros(2, dtype=np.int64)), "C"),
        (lambda: badet.ransac.find_homography(np.full((8, 2), np.nan), np.ones((8, 2))), "x1"),
        (lambda: badet.ransac.find_homography(np.ones((8, 3)), np.ones((8, 2))), "x1: expected shape"),
        (lambda: badet.solver.least_squares(lambda x: x, np.array([np.nan])), "x0"),
        (lambda: badet.se3_exp(np.ones(6, dtype=np.int64)), "xi: expected dtype float64"),
    ],
)
def test_bad_input_names_the_argument(call, message):
    with pytest.raises(ValueError) as info:
        call()
    text = str(info.value)
    if ":" in message:
        assert message in text, text
    else:  # the bare name, as a word: "a: ...", "a[0].w ...", "'x1' ..."
        assert re.search(r"(^|[\s'(])" + re.escape(message) + r"([\[:.\s']|$)", text), text


def test_unpickled_arrays_are_accepted_and_other_dtypes_refused():
    """Arrays from another process (pickle: multiprocessing, Dask) carry their own dtype object."""
    a = pickle.loads(pickle.dumps(GOOD_BOX))
    assert a.dtype is not GOOD_BOX.dtype
    np.testing.assert_allclose(badet.pairwise_iou(a, a), [[1.0]], atol=1e-12)
    with pytest.raises(ValueError, match=r"a: expected dtype float64, got >f8"):
        badet.pairwise_iou(GOOD_BOX.astype(">f8"), GOOD_BOX)
    with pytest.raises(ValueError, match=r"a: expected dtype float64, got float32"):
        badet.pairwise_iou(GOOD_BOX.astype(np.float32), GOOD_BOX)
