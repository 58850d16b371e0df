"""Tests of the tracking bindings: the tracker on synthetic scenes, assignment against brute force,
the KITTI writer / reader / evaluator on a hand-made sequence, real data when present, bad input."""

import itertools
import math
import os
from pathlib import Path

import numpy as np
import pytest

import badet
from badet import tracking


def car(k, t, vx=0.1, vz=0.5):
    return [3.0 * k - 3.0 + vx * t, 0.8, 15.0 + 5.0 * k + vz * t, 4.0, 1.8, 1.5, -math.pi / 2]


def test_tracker_keeps_ids_of_constant_velocity_cars():
    tr = badet.Tracker()
    first = None
    for t in range(20):
        boxes = np.array([car(0, t), car(1, t), car(2, t)])
        ids = tr.update(boxes, np.ones(3))
        assert ids.shape == (3,)
        if first is None:
            first = ids.copy()
        np.testing.assert_array_equal(ids, first)
    assert len(set(first.tolist())) == 3
    out = tr.tracks()
    assert out["boxes"].shape == (3, 7)
    np.testing.assert_allclose(out["boxes"][np.argsort(out["detections"])], boxes, atol=1e-3)
    assert tr.stats["frames"] == 20 and tr.stats["tracks_started"] == 3
    tls = tr.tracklets()
    assert [t["id"] for t in tls] == sorted(first.tolist())
    assert tls[0]["frames"].tolist() == list(range(20))


def test_min_hits_and_options_as_dict_or_keywords():
    for tr in (badet.Tracker({"min_hits": 2}), badet.Tracker(min_hits=2), tracking.Tracker({"min_hits": 2})):
        for t in range(3):
            tr.update(np.array([car(0, t)]), np.ones(1))
        # A second car at frame 3: hit streak 1, not yet reported; reported at its second frame.
        ids = tr.update(np.array([car(0, 3), car(1, 3)]), np.ones(2))
        assert ids[0] > 0 and ids[1] == -1
        ids = tr.update(np.array([car(0, 4), car(1, 4)]), np.ones(2))
        assert ids[1] > 0


def test_heading_vote_turns_a_track_born_turned():
    """The first detection is turned by pi; later ones outvote it (heading_vote, default on)."""
    for vote in (True, False):
        tr = badet.Tracker(heading_vote=vote)
        first = car(0, 0)
        first[6] += math.pi
        tr.update(np.array([first]), np.ones(1))
        for t in range(1, 8):
            tr.update(np.array([car(0, t)]), np.ones(1))
        yaw = tr.tracks()["boxes"][0, 6]
        off = abs(math.remainder(yaw + math.pi / 2, 2 * math.pi))
        assert (off < 1e-6) if vote else (off > math.pi - 1e-6)
        assert tr.stats["heading_turns"] == (1 if vote else 0)


def test_immortal_policy_recovers_after_a_long_gap():
    ids = []
    tr = badet.Tracker(policy="immortal")
    for t in range(30):
        visible = t < 10 or t >= 18
        boxes = np.array([car(0, t)]) if visible else np.zeros((0, 7))
        out = tr.update(boxes, np.ones(len(boxes)))
        if visible and out[0] > 0:
            ids.append(out[0])
    assert ids[0] == ids[-1]


def test_tracker_rejects_bad_options_and_input():
    with pytest.raises(ValueError, match="unknown name 'max_ages'"):
        badet.Tracker(max_ages=3)
    with pytest.raises(ValueError, match="min_hits"):
        badet.Tracker(min_hits=0)
    with pytest.raises(ValueError, match="metric"):
        badet.Tracker(metric="iou")
    with pytest.raises(ValueError, match="threshold"):
        badet.Tracker(threshold="high")
    badet.Tracker(assignment="greedy")
    with pytest.raises(ValueError, match=r"assignment'\]: expected 'optimal' or 'greedy'"):
        badet.Tracker(assignment="auction")
    with pytest.raises(ValueError, match="given twice"):
        badet.Tracker({"min_hits": 1}, min_hits=2)
    tr = badet.Tracker()
    with pytest.raises(ValueError, match="boxes"):
        tr.update(np.zeros((2, 6)), np.ones(2))
    with pytest.raises(ValueError, match="float64"):
        tr.update(np.array([car(0, 0)], dtype=np.float32), np.ones(1))
    with pytest.raises(ValueError, match="scores"):
        tr.update(np.array([car(0, 0)]), np.ones(2))
    bad = np.array([car(0, 0), car(1, 0)])
    bad[1, 4] = -1.0
    with pytest.raises(ValueError, match=r"boxes\[1\]\.w"):
        tr.update(bad, np.ones(2))
    bad[1, 4] = np.nan  # the argument and the row
    with pytest.raises(ValueError, match=r"boxes: must be finite, row 1 "):
        tr.update(bad, np.ones(2))
    with pytest.raises(ValueError, match=r"scores\[0\]"):
        tr.update(np.array([car(0, 0)]), np.array([np.nan]))
    with pytest.raises(ValueError, match="T_world_cam"):
        tr.update(np.array([car(0, 0)]), np.ones(1), np.eye(3))
    assert tr.stats["frames"] == 0


def brute_force(cost):
    n, m = cost.shape
    best = math.inf
    if n <= m:
        for cols in itertools.permutations(range(m), n):
            best = min(best, sum(cost[i, j] for i, j in enumerate(cols)))
    else:
        for rows in itertools.permutations(range(n), m):
            best = min(best, sum(cost[i, j] for j, i in enumerate(rows)))
    return best


def test_linear_assignment_matches_brute_force_permutations():
    rng = np.random.default_rng(5)
    for _ in range(200):
        n, m = rng.integers(1, 6, size=2)
        cost = rng.normal(size=(n, m))
        rows, cols = tracking.linear_assignment(cost)
        assert len(rows) == min(n, m)
        assert len(set(rows.tolist())) == len(rows) and len(set(cols.tolist())) == len(cols)
        assert cost[rows, cols].sum() == pytest.approx(brute_force(cost), abs=1e-12)
    # Gating: only cost <= max_cost may be matched, and the most such pairs come first: (0, 1) + (1, 0)
    # rather than the cheaper (0, 0) alone.
    cost = np.array([[0.1, 0.9], [0.8, 0.95]])
    rows, cols = tracking.linear_assignment(cost, max_cost=0.92)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(0, 1), (1, 0)]
    rows, cols = tracking.linear_assignment(cost, max_cost=0.5, method="greedy")
    assert list(zip(rows.tolist(), cols.tolist())) == [(0, 0)]
    with pytest.raises(ValueError, match="cost"):
        tracking.linear_assignment(np.zeros(3))
    with pytest.raises(ValueError, match="method"):
        tracking.linear_assignment(np.zeros((2, 2)), method="hungarian")


def write_labels(path, rows):
    with open(path, "w") as f:
        for frame, tid, x in rows:
            # h w l = 1.5 2 4, bottom centre (x, 1.55, 20), ry 0
            f.write(f"{frame} {tid} Car 0 0 0 100 100 200 200 1.5 2 4 {x} 1.55 20 0\n")


def test_evaluator_on_a_hand_made_sequence(tmp_path):
    # Ground-truth car 0 in frames 0-2; tracker ids 5, 5, 6 on it: one ID switch (frame 2 follows a
    # matched frame) and one fragmentation; MOTA = 1 - 1 / 3; TP 3; MOTP 1.
    labels = tmp_path / "gt.txt"
    write_labels(labels, [(0, 0, 0.0), (1, 0, 0.0), (2, 0, 0.0)])
    results = tmp_path / "res.txt"
    box = [0.0, 0.8, 20.0, 4.0, 2.0, 1.5, 0.0]
    tracking.write_kitti_tracking_results(
        str(results), [0, 1, 2], [5, 5, 6], np.tile([100.0, 100, 200, 200], (3, 1)), np.array([box] * 3), np.ones(3)
    )
    back = tracking.read_kitti_tracking_results(str(results))
    np.testing.assert_allclose(back["box3d"], [box] * 3, atol=1e-5)
    assert back["track_id"].tolist() == [5, 5, 6]
    r = tracking.evaluate_clear_mot([str(labels)], [str(results)])
    assert (r["tp"], r["fp"], r["fn"], r["id_switches"], r["fragments"]) == (3, 0, 0, 1, 1)
    assert r["mota"] == pytest.approx(2.0 / 3.0)
    assert r["motp"] == pytest.approx(1.0, abs=1e-5)
    s = tracking.evaluate_kitti_mot([str(labels)], [str(results)], {"recall_steps": 3})
    assert s["best"]["mota"] == pytest.approx(2.0 / 3.0)
    with pytest.raises(ValueError, match="unknown name 'iou'"):
        tracking.evaluate_clear_mot([str(labels)], [str(results)], {"iou": 0.5})
    with pytest.raises(ValueError, match="result_files"):
        tracking.evaluate_clear_mot([str(labels)], [])
    lab = tracking.read_kitti_labels(str(labels))
    np.testing.assert_allclose(lab["box3d"][0], [0.0, 0.8, 20.0, 4.0, 2.0, 1.5, 0.0])
    with pytest.raises(ValueError, match=r"box3d\[0\]\.h"):
        tracking.write_kitti_tracking_results(
            str(results), [0], [1], np.array([[0.0, 0, 1, 1]]), np.array([[0, 0, 0, 1, 1, 0, 0.0]]), np.ones(1)
        )


def data_root():
    for var in ("BADET_DATA_DIR",):
        if os.environ.get(var):
            return Path(os.environ[var]) / "kitti-tracking"
    return Path(__file__).resolve().parents[2].parent / "shared" / "data" / "kitti-tracking"


def test_kitti_sequence_0000_end_to_end(tmp_path):
    root = data_root()
    det_file = root / "detections" / "pointrcnn_Car" / "0000.txt"
    if not det_file.is_file():
        pytest.skip("KITTI tracking data not found (set BADET_DATA_DIR)")
    dets = tracking.read_kitti_detections(str(det_file))
    tr = badet.Tracker()
    rows = {"frame": [], "id": [], "box2d": [], "box3d": [], "score": []}
    for f in range(int(dets["frame"].max()) + 1):
        sel = np.flatnonzero(dets["frame"] == f)
        tr.update(dets["box3d"][sel], dets["score"][sel])
        out = tr.tracks()
        for i, tid in enumerate(out["ids"]):
            d = sel[out["detections"][i]]
            rows["frame"].append(f)
            rows["id"].append(tid)
            rows["box2d"].append(dets["box2d"][d])
            rows["box3d"].append(out["boxes"][i])
            rows["score"].append(out["scores"][i])
    res = tmp_path / "0000.txt"
    tracking.write_kitti_tracking_results(
        str(res), rows["frame"], rows["id"], np.array(rows["box2d"]), np.array(rows["box3d"]), np.array(rows["score"])
    )
    s = tracking.evaluate_kitti_mot([str(root / "label_02" / "0000.txt")], [str(res)])
    assert s["samota"] > 0.9
    assert s["best"]["mota"] > 0.8


def test_ab3dmot_preset_reproduces_ab3dmot_v1_rows_on_kitti_0000():
    """preset='ab3dmot' against AB3DMOT v1's own output for the same detections, row for row: the
    boxes (bottom centre, as the files hold them), the ids (same start order) and the scores."""
    root = data_root()
    det_file = root / "detections" / "pointrcnn_Car" / "0000.txt"
    ref_file = root / "ab3dmot_v1_results" / "0000.txt"
    if not det_file.is_file() or not ref_file.is_file():
        pytest.skip("KITTI tracking data or AB3DMOT v1 results not found (set BADET_DATA_DIR)")
    dets = tracking.read_kitti_detections(str(det_file))
    ref = tracking.read_kitti_tracking_results(str(ref_file))
    tr = badet.Tracker(preset="ab3dmot")
    ours = {}
    for f in range(int(dets["frame"].max()) + 1):
        sel = np.flatnonzero(dets["frame"] == f)
        tr.update(dets["box3d"][sel], dets["score"][sel])
        out = tr.tracks()
        for tid, box, score in zip(out["ids"], out["boxes"], out["scores"]):
            ours[(f, int(tid))] = np.r_[box, score]
    theirs = {(int(f), int(i)): np.r_[b, s] for f, i, b, s in zip(ref["frame"], ref["track_id"], ref["box3d"], ref["score"])}
    # The reference's ids start at 1 in this sequence; its values have 6 decimals.
    assert len(ours) == len(theirs)
    equal = sum(1 for key, v in theirs.items() if key in ours and np.allclose(ours[key], v, rtol=0, atol=2e-6))
    assert equal >= 0.99 * len(theirs)


def test_reports_without_a_match_have_no_detection():
    tr = badet.Tracker(preset="ab3dmot")
    for t in range(4):
        tr.update(np.array([car(0, t)]), np.ones(1))
    ids = tr.update(np.zeros((0, 7)), np.zeros(0))
    assert ids.shape == (0,)
    out = tr.tracks()
    assert out["ids"].tolist() == [1] and out["detections"].tolist() == [-1]
    with pytest.raises(ValueError, match="preset"):
        badet.Tracker(preset="ab3dmot_v2")
