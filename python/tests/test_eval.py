"""3D AP / APH evaluation from numpy arrays: a hand-worked frame and bad input."""

import math

import numpy as np
import pytest

from badet import evaluation


def test_hand_worked_frame():
    gt = np.array([[0, 0, 10, 2, 2, 2, 0], [3, 0, 20, 4, 2, 1.5, 0], [0, 0, 60, 4, 2, 1.5, 0]], dtype=float)
    d1 = gt[0].copy()
    d1[6] = math.pi / 2  # same square box, heading off by pi/2
    d2 = gt[1].copy()
    d2[0] += 1.0  # IoU 0.6
    ev = evaluation.ApEvaluator()
    ev.add_frame(np.stack([d1, d2]), np.array([0.9, 0.8]), gt)
    r = ev.result()
    b0 = r["bands"][0]
    assert b0["num_gt"] == 2
    assert b0["ap"][0] == pytest.approx(0.5)
    assert b0["aph"][0] == pytest.approx(0.25)
    assert b0["ap"][1] == pytest.approx(1.0)
    assert b0["aph"][1] == pytest.approx(0.75)
    assert math.isnan(r["bands"][1]["ap"][0])
    assert r["bands"][2]["ap"][1] == 0.0
    assert r["overall"]["num_gt"] == 3
    assert r["num_frames"] == 1


def test_ignore_and_empty_frames():
    gt = np.array([[0, 0, 35, 4, 2, 1.5, 0]])
    ev = evaluation.ApEvaluator(iou_thresholds=[0.5], band_edges=[40])
    ev.add_frame(gt, np.array([0.7]), gt, gt_ignore=np.array([True]))
    ev.add_frame(np.zeros((0, 7)), np.zeros(0), np.zeros((0, 7)))
    r = ev.result()
    assert len(r["bands"]) == 2
    assert r["bands"][0]["num_gt"] == 0
    assert r["bands"][0]["fp"] == [0]
    assert r["bands"][0]["tp"] == [0]


def test_interpolated_ap():
    r = np.array([0.25, 0.25, 0.5, 0.75])
    p = np.array([1.0, 0.5, 2.0 / 3.0, 0.75])
    assert evaluation.interpolated_ap(r, p) == pytest.approx(0.625)


def test_bad_input():
    ev = evaluation.ApEvaluator()
    gt = np.array([[0, 0, 10, 4, 2, 1.5, 0]])
    with pytest.raises(ValueError, match=r"boxes: expected shape \(N, 7\)"):
        ev.add_frame(np.zeros((2, 6)), np.zeros(2), gt)
    with pytest.raises(ValueError, match="scores"):
        ev.add_frame(gt, np.zeros(3), gt)
    with pytest.raises(ValueError, match="gt_ignore"):
        ev.add_frame(gt, np.ones(1), gt, gt_ignore=np.zeros(2, dtype=bool))
    bad = gt.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"boxes: must be finite, row 0 "):
        ev.add_frame(bad, np.ones(1), gt)
    with pytest.raises(ValueError, match="iou_thresholds"):
        evaluation.ApEvaluator(iou_thresholds=[1.5])
    with pytest.raises(ValueError, match="unknown class"):
        ev.add_frame(gt, np.ones(1), gt, classes=["bus"])
    with pytest.raises(ValueError, match="precision"):
        evaluation.interpolated_ap(np.zeros(3), np.zeros(2))
