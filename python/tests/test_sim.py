"""Simulated sequences from Python: shapes, determinism, geometry of depth, detections."""

import numpy as np
import pytest

from badet import sim

SMALL = dict(num_frames=6, width=160, height=64, fx=100.0, fy=100.0, cx=80.0, cy=26.0)


def test_sequence_shapes_and_determinism():
    a = sim.generate_sequence(3, **SMALL)
    b = sim.generate_sequence(3, options=SMALL)
    assert a["images"].shape == (6, 64, 160)
    assert a["images"].dtype == np.float32
    assert a["depth"].shape == (6, 64, 160)
    assert a["T_world_cam"].shape == (6, 4, 4)
    np.testing.assert_allclose(a["T_world_cam"][0], np.eye(4), atol=1e-9)
    assert np.array_equal(a["images"], b["images"])
    assert len(a["objects"]) == 6
    for oa, ob in zip(a["objects"], b["objects"]):
        assert oa["box_cam"].shape[1] == 7
        assert np.array_equal(oa["box_cam"], ob["box_cam"])
        assert np.all((oa["visibility"] >= 0) & (oa["visibility"] <= 1))
    c = sim.generate_sequence(4, **SMALL)
    assert not np.array_equal(a["images"], c["images"])


def test_ground_depth_and_sky():
    s = sim.generate_sequence(1, frames=[0], **SMALL, traffic_density=0.0, parked_density=0.0)
    K = s["camera"]["K"]
    depth = s["depth"][0]
    v = np.arange(64) + 0.5
    dy = (v - K[1, 2]) / K[1, 1]
    below = dy > 0
    expected = 1.65 / dy[below]
    np.testing.assert_allclose(depth[below, :], np.repeat(expected[:, None], 160, axis=1), rtol=1e-5)
    assert np.all(np.isinf(depth[~below, :]))


def test_frames_subset_matches_full_render_and_rgb():
    full = sim.generate_sequence(2, **SMALL)
    part = sim.generate_sequence(2, frames=[4, 1], rgb=True, **SMALL)
    assert np.array_equal(part["images"][0], full["images"][4])
    assert np.array_equal(part["objects"][1]["id"], full["objects"][1]["id"])
    assert part["rgb"].shape == (2, 64, 160, 3)


def test_detections():
    d = sim.simulate_detections(5, frames=[0, 1, 2], num_frames=10)
    assert len(d) == 3
    for f in d:
        n = f["boxes"].shape[0]
        assert f["boxes"].shape == (n, 7)
        assert f["scores"].shape == (n,)
        assert f["sigma"].shape == (n, 7)
        assert np.all(f["sigma"] > 0)
        assert np.all((f["scores"] > 0) & (f["scores"] < 1))
    again = sim.simulate_detections(5, frames=[0, 1, 2], num_frames=10)
    assert np.array_equal(d[2]["boxes"], again[2]["boxes"])
    gt = sim.generate_sequence(5, frames=[0], num_frames=10, render=False)["objects"][0]
    assert set(d[0]["gt_id"][d[0]["gt_id"] >= 0]) <= set(gt["id"])


def test_pipeline_detections_are_the_detections_as_detect_dicts():
    raw = sim.simulate_detections(5, frames=[0, 1, 2], num_frames=10)
    dicts = sim.pipeline_detections(5, frames=[0, 1, 2], num_frames=10)
    assert len(dicts) == len(raw)
    for d, r in zip(dicts, raw):
        assert set(d) == {"boxes3d", "boxes2d", "scores", "sigma", "classes"}
        assert np.array_equal(d["boxes3d"], r["boxes"])
        assert np.array_equal(d["boxes2d"], r["box2d"])
        assert d["classes"].dtype == np.int64
        assert [sim.CLASS_NAMES[c] for c in d["classes"]] == list(r["cls"])
    with pytest.raises(ValueError):
        sim.pipeline_detections(5, no_such_option=1)


def test_bad_options():
    with pytest.raises(ValueError, match="unknown option 'no_such'"):
        sim.generate_sequence(0, no_such=1)
    with pytest.raises(ValueError, match="num_frames"):
        sim.generate_sequence(0, num_frames=0)
    with pytest.raises(ValueError, match="frames"):
        sim.generate_sequence(0, frames=[200])
    with pytest.raises(ValueError, match=r"road'\]: expected 'from_seed', 'city' or 'highway'"):
        sim.generate_sequence(0, road="motorway", render=False)
    with pytest.raises(ValueError, match="road.*wrong type"):
        sim.generate_sequence(0, road=1, render=False)
    with pytest.raises(ValueError, match="detector_options"):
        sim.simulate_detections(0, frames=[0], detector_options={"persistent_share": 2.0})
