"""badet.batch: many sequences on C++ threads give what each sequence gives alone, and what the
single-sequence bindings (simulator, detector, tracker, evaluator) give on the same input."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

import badet

FRAMES = 12
SEEDS = [3, 0, 5]
TIMING_KEYS = {"detect_s", "features_s", "tracking_s", "matching_s", "tracks_s", "oba_s", "post_s"}


def assert_same(a, b, where="result"):
    """Exact equality of nested dicts / lists / arrays, timings excepted."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            if k not in TIMING_KEYS:
                assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b), where
    else:
        assert a == b, where


@pytest.fixture(scope="module")
def batch_runs():
    return badet.batch.run_sim_pipelines(SEEDS, num_threads=3, sequence_options={"num_frames": FRAMES})


def test_batch_equals_each_sequence_alone(batch_runs):
    assert [r["seed"] for r in batch_runs] == SEEDS
    for seed, run in zip(SEEDS, batch_runs):
        alone = badet.batch.run_sim_pipelines([seed], num_threads=1, sequence_options={"num_frames": FRAMES})
        assert_same(run, alone[0], f"seed {seed}")


def test_result_does_not_depend_on_threads_or_order(batch_runs):
    reordered = badet.batch.run_sim_pipelines(SEEDS[::-1], num_threads=2, sequence_options={"num_frames": FRAMES})
    assert_same(batch_runs, reordered[::-1])


def test_shapes_and_stages(batch_runs):
    run = batch_runs[0]
    assert run["stage_names"][0] == "first stage" and len(run["stages"]) == 5
    assert all(len(stage) == FRAMES for stage in run["stages"])
    assert len(run["ground_truth"]) == FRAMES and len(run["ap"]) == 5
    assert run["stats"]["frames"] == FRAMES
    # Something happened: detections, tracks, and OBA refined at least one tracklet over the seeds.
    assert sum(len(f["boxes"]) for f in run["stages"][0]) > FRAMES
    assert sum(r["stats"]["refined_tracklets"] for r in batch_runs) > 0


def test_ground_truth_and_first_stage_match_the_simulator_bindings(batch_runs):
    for seed, run in zip(SEEDS, batch_runs):
        seq = badet.sim.generate_sequence(seed, num_frames=FRAMES, render=False)
        dets = badet.sim.simulate_detections(seed, num_frames=FRAMES)
        for f in range(FRAMES):
            gt, obj = run["ground_truth"][f], seq["objects"][f]
            np.testing.assert_array_equal(gt["boxes"], obj["box_cam"])
            np.testing.assert_array_equal(gt["ids"], obj["id"])
            # The benchmark rule, recomputed: ignored when barely visible or beyond 80 m (bird's-eye view).
            dist = np.hypot(obj["box_cam"][:, 0], obj["box_cam"][:, 2])
            ignore = (obj["visibility"] < 0.1) | (obj["visible_pixels"] < 20) | (dist > 80)
            np.testing.assert_array_equal(gt["ignore"], ignore)
            # First stage = the detector's boxes, in detection order.
            first = run["stages"][0][f]
            np.testing.assert_array_equal(first["detections"], np.arange(len(dets[f]["boxes"])))
            np.testing.assert_array_equal(first["boxes"], dets[f]["boxes"])
            np.testing.assert_array_equal(first["scores"], dets[f]["scores"])
            np.testing.assert_array_equal(gt["detection_gt_ids"], dets[f]["gt_id"])


def test_per_stage_ap_matches_the_evaluator_binding(batch_runs):
    for run in batch_runs:
        for s, stage in enumerate(run["stages"]):
            ev = badet.evaluation.ApEvaluator()
            for out, gt in zip(stage, run["ground_truth"]):
                ev.add_frame(out["boxes"], out["scores"], gt["boxes"], gt["ignore"])
            assert_same(ev.result(), run["ap"][s], f"seed {run['seed']} stage {s}")


def test_options_reach_the_pipeline():
    plain = badet.batch.run_sim_pipelines([0], sequence_options={"num_frames": FRAMES}, evaluate=False)[0]
    assert plain["ap"] is None
    no_oba = badet.batch.run_sim_pipelines(
        [0], sequence_options={"num_frames": FRAMES}, pipeline_options={"refine": False}, evaluate=False
    )[0]
    assert no_oba["stats"]["refined_tracklets"] == 0
    other_detector = badet.batch.run_sim_pipelines(
        [0], sequence_options={"num_frames": FRAMES}, detector_seed=7, evaluate=False
    )[0]
    dets = badet.sim.simulate_detections(0, num_frames=FRAMES, detector_seed=7)
    np.testing.assert_array_equal(other_detector["stages"][0][4]["boxes"], dets[4]["boxes"])


def test_sim_batch_bad_input():
    with pytest.raises(ValueError, match="seeds"):
        badet.batch.run_sim_pipelines("abc")
    with pytest.raises(ValueError, match="num_threads"):
        badet.batch.run_sim_pipelines([0], num_threads=-1)
    with pytest.raises(ValueError, match="unknown name 'tua'"):
        badet.batch.run_sim_pipelines([0], pipeline_options={"tua": 2})
    with pytest.raises(ValueError, match="unknown option 'frames'"):
        badet.batch.run_sim_pipelines([0], sequence_options={"frames": 2})
    with pytest.raises(ValueError, match="reference_options"):
        badet.batch.run_sim_pipelines([0], reference_options={"rows": 0})
    with pytest.raises(ValueError, match="ground_truth: unknown name"):
        badet.batch.run_sim_pipelines([0], ground_truth={"min_vis": 0.2})
    with pytest.raises(ValueError, match="detector_options"):
        badet.batch.run_sim_pipelines([0], detector_options={"depth_sigma0": -1.0})
    assert badet.batch.run_sim_pipelines([]) == []


# ---- track_sequences ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def box_sequences():
    """Simulated detections of four sequences, with and without ego poses."""
    seqs = []
    for seed in range(4):
        poses = badet.sim.generate_sequence(seed, num_frames=25, render=False)["T_world_cam"]
        dets = badet.sim.simulate_detections(seed, num_frames=25)
        seqs.append([{"boxes": d["boxes"], "scores": d["scores"], "T_world_cam": T} for d, T in zip(dets, poses)])
    return seqs


def test_track_sequences_equals_the_tracker_frame_by_frame(box_sequences):
    for options in ({}, {"policy": "max_age", "max_age": 2, "metric": "iou_bev", "threshold": 0.1}):
        out = badet.batch.track_sequences(box_sequences, num_threads=2, **options)
        assert len(out) == len(box_sequences)
        for seq, ids in zip(box_sequences, out):
            tracker = badet.Tracker(**options)
            expected = [tracker.update(f["boxes"], f["scores"], f["T_world_cam"]) for f in seq]
            assert len(ids) == len(expected)
            for a, b in zip(ids, expected):
                assert a.dtype == np.int64
                np.testing.assert_array_equal(a, b)
        assert max(int(a.max(initial=-1)) for ids in out for a in ids) > 1  # tracks were made


def test_track_sequences_threads_tuples_and_no_poses(box_sequences):
    one = badet.batch.track_sequences(box_sequences, num_threads=1)
    many = badet.batch.track_sequences(box_sequences, num_threads=4)
    tuples = badet.batch.track_sequences(
        [[(f["boxes"], f["scores"], f["T_world_cam"]) for f in s] for s in box_sequences], num_threads=0
    )
    assert_same(one, many)
    assert_same(one, tuples)
    no_pose = [[(f["boxes"], f["scores"]) for f in s] for s in box_sequences]
    out = badet.batch.track_sequences(no_pose, options={"metric": "iou_3d", "threshold": 0.01})
    tracker = badet.Tracker(metric="iou_3d", threshold=0.01)
    expected = [tracker.update(b, s) for b, s in no_pose[0]]
    assert_same(out[0], expected)
    assert badet.batch.track_sequences([]) == []
    assert badet.batch.track_sequences([[]]) == [[]]


def test_track_sequences_bad_input(box_sequences):
    good = box_sequences[0][0]
    boxes, scores = good["boxes"], good["scores"]

    def frames(**frame):
        return [[good, good], [good, dict(good, **frame)]]

    with pytest.raises(ValueError, match=r"sequences\[1\]\[1\]\['boxes'\]: expected shape \(N, 7\)"):
        badet.batch.track_sequences(frames(boxes=boxes[:, :6]))
    with pytest.raises(ValueError, match=r"sequences\[1\]\[1\]\['boxes'\]: expected dtype float64"):
        badet.batch.track_sequences(frames(boxes=boxes.astype(np.float32)))
    nan_boxes = boxes.copy()
    nan_boxes[0, 2] = np.nan
    with pytest.raises(ValueError, match=r"sequences\[1\]\[1\]\['boxes'\]: must be finite"):
        badet.batch.track_sequences(frames(boxes=nan_boxes))
    with pytest.raises(ValueError, match=r"sequences\[1\]\[1\]\['scores'\]: expected shape"):
        badet.batch.track_sequences(frames(scores=scores[:-1]))
    with pytest.raises(ValueError, match=r"\['scores'\]: must be finite"):
        badet.batch.track_sequences(frames(scores=np.full(len(scores), np.nan)))
    with pytest.raises(ValueError, match=r"\['T_world_cam'\]: expected shape \(4, 4\)"):
        badet.batch.track_sequences(frames(T_world_cam=np.eye(3)))
    with pytest.raises(ValueError, match=r"sequences\[1\]\[1\]: unknown key 'box'"):
        badet.batch.track_sequences(frames(box=boxes))
    with pytest.raises(ValueError, match="for every frame of a sequence or for none"):
        badet.batch.track_sequences([[good, (boxes, scores)]])
    with pytest.raises(ValueError, match=r"sequences\[0\]: expected a list of frames"):
        badet.batch.track_sequences([good])
    with pytest.raises(ValueError, match="unknown name 'metrc'"):
        badet.batch.track_sequences([[good]], metrc="iou_3d")
    with pytest.raises(ValueError, match="num_threads"):
        badet.batch.track_sequences([[good]], num_threads=-2)


# ---- against the C++ example on the same input ---------------------------------------------------


def badet_demo_binary():
    """The badet_demo built from this tree: $BADET_DEMO, or scripts/test.sh's build."""
    if os.environ.get("BADET_DEMO"):
        return pathlib.Path(os.environ["BADET_DEMO"])
    root = pathlib.Path(__file__).resolve().parents[2]
    return root / "build" / "test" / "examples" / "badet_demo" / "badet_demo"


def test_matches_badet_demo_json(tmp_path):
    """The C++ main job on the same seeds: first stage and 3D tracking AP, tracklets, matches and
    RANSAC inliers agree exactly. The OBA stages are not compared here, though both sides run the
    same OBA settings: run_sim_pipelines takes PipelineOptions' defaults (a Cauchy loss of scale 1,
    default_oba_options in badet/pipeline/pipeline.hpp), and badet_demo's defaults (--loss cauchy,
    --loss-scale 1) are the same."""
    demo = badet_demo_binary()
    if not demo.is_file():
        pytest.skip(f"no badet_demo at {demo} (set BADET_DEMO or run scripts/test.sh)")
    out = tmp_path / "demo.json"
    frames = 30
    subprocess.run([str(demo), "--seeds", "1-2", "--frames", str(frames), "--quiet", "--json", str(out)],
                   check=True, capture_output=True, timeout=600)
    demo_json = json.loads(out.read_text())
    runs = badet.batch.run_sim_pipelines([1, 2], num_threads=2, sequence_options={"num_frames": frames}, evaluate=False)
    for s in (0, 1):  # first stage, + 3D tracking
        stage = demo_json["stages"][s]
        ev = badet.evaluation.ApEvaluator()
        for run in runs:
            for o, gt in zip(run["stages"][s], run["ground_truth"]):
                ev.add_frame(o["boxes"], o["scores"], gt["boxes"], gt["ignore"])
        r = ev.result()
        assert stage["name"] == runs[0]["stage_names"][s]
        assert r["num_detections"] == stage["ap"]["num_detections"]
        for t in range(2):
            assert r["overall"]["ap"][t] == pytest.approx(stage["ap"]["overall"]["ap"][t], rel=1e-12, abs=1e-12)
            assert r["overall"]["aph"][t] == pytest.approx(stage["ap"]["overall"]["aph"][t], rel=1e-12, abs=1e-12)
        assert r["overall"]["tp"] == stage["ap"]["overall"]["tp"] and r["overall"]["fp"] == stage["ap"]["overall"]["fp"]
    for key in ("tracklets", "frame_pairs", "matches", "inliers"):
        assert sum(run["stats"][key] for run in runs) == demo_json[key], key
    for key, demo_key in (("ransac_runs", "runs"), ("ransac_samples", "samples"),
                          ("ransac_local_optimisations", "local_optimisations")):
        assert sum(run["stats"][key] for run in runs) == demo_json["ransac"][demo_key], key
    for k, demo_key in enumerate(("pairs_none", "pairs_essential", "pairs_fundamental")):
        assert sum(run["stats"]["pairs_by_model"][k] for run in runs) == demo_json["ransac"][demo_key], demo_key
