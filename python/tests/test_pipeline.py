"""badet.Pipeline with Python detectors: the stages, determinism, and errors for bad detectors."""

import numpy as np
import pytest

import badet

CAMERA = (721.5, 721.5, 609.6, 172.9)


class MovingCar:
    """A car driving away at 10 m/s seen at 10 Hz, with fixed random unit features on 4 x 4 cells."""

    def __init__(self, frames=12):
        rng = np.random.default_rng(0)
        self.features = rng.normal(size=(8, 4, 4)).astype(np.float32)
        self.frames = frames

    def detect(self, index, image, T_world_cam):
        z = 20.0 + 1.0 * index
        box = np.array([[0.5, 0.9, z, 4.0, 1.7, 1.5, 0.0]])
        u = CAMERA[0] * 0.5 / z + CAMERA[2]
        half = CAMERA[0] * 2.0 / z
        return {"boxes3d": box, "boxes2d": np.array([[u - half, 150.0, u + half, 190.0]]), "scores": np.array([0.8])}

    def roi_features(self, index, image, boxes2d):
        return np.repeat(self.features[None], len(boxes2d), axis=0)


def run(det, frames=12, **options):
    p = badet.Pipeline(det, camera=CAMERA, **options)
    online = [p.push() for _ in range(frames)]
    return online, p.finish()


def test_stages_and_tracklets():
    online, r = run(MovingCar())
    assert r["stage_names"][0] == "first stage"
    assert len(r["stages"]) == 5
    first, tracked = r["stages"][0], r["stages"][1]
    assert len(first) == 12 and all(f["boxes"].shape == (1, 7) for f in first)
    assert all((f["track_ids"] == 1).all() for f in tracked)
    np.testing.assert_allclose(first[3]["boxes"][0, 2], 23.0)
    assert len(r["tracklets"]) == 1 and r["tracklets"][0]["frames"] == list(range(12))
    assert r["stats"]["frames"] == 12
    # Online output: nothing for the first online_delay (5) frames, then frame t - 5.
    assert all(len(o["boxes"]) == 0 for o in online[:5])
    assert all(len(o["boxes"]) == 1 for o in online[5:])


def test_deterministic():
    _, a = run(MovingCar())
    _, b = run(MovingCar())
    for sa, sb in zip(a["stages"], b["stages"]):
        for fa, fb in zip(sa, sb):
            np.testing.assert_array_equal(fa["boxes"], fb["boxes"])


def test_bad_detectors_and_options():
    class NoFeatures:
        def detect(self, index, image, pose):
            return {}

    with pytest.raises(ValueError, match="roi_features"):
        badet.Pipeline(NoFeatures(), camera=CAMERA)

    class BadShape(MovingCar):
        def detect(self, index, image, pose):
            d = super().detect(index, image, pose)
            d["boxes3d"] = d["boxes3d"][:, :6]
            return d

    p = badet.Pipeline(BadShape(), camera=CAMERA)
    with pytest.raises(ValueError, match=r"boxes3d.*\(N, 7\)"):
        p.push()

    class BadFeatures(MovingCar):
        def roi_features(self, index, image, boxes2d):
            return np.zeros((len(boxes2d), 8, 4))

    p = badet.Pipeline(BadFeatures(), camera=CAMERA)
    with pytest.raises(ValueError, match=r"\(M, C, H, W\)"):
        p.push()

    class NanFeatures(MovingCar):
        def roi_features(self, index, image, boxes2d):
            f = super().roi_features(index, image, boxes2d).copy()
            f[0, 3, 1, 2] = np.nan
            return f

    with pytest.raises(ValueError, match=r"roi_features\[0\] must be finite"):
        badet.Pipeline(NanFeatures(), camera=CAMERA).push()

    class IntFeatures(MovingCar):
        def roi_features(self, index, image, boxes2d):
            return (100 * super().roi_features(index, image, boxes2d)).astype(np.int32)

    with pytest.raises(ValueError, match="expected float32 or float64 features, got dtype int32"):
        badet.Pipeline(IntFeatures(), camera=CAMERA).push()

    with pytest.raises(ValueError, match="unknown name 'tua'"):
        badet.Pipeline(MovingCar(), camera=CAMERA, tua=3)
    with pytest.raises(ValueError, match="camera"):
        badet.Pipeline(MovingCar(), camera=(1.0, 2.0))
    with pytest.raises(ValueError, match="T_world_cam"):
        badet.Pipeline(MovingCar(), camera=CAMERA).push(T_world_cam=np.eye(3))


def test_pipeline_acceptance_option_and_unknown_names():
    import badet

    class Empty:
        def detect(self, index, image, T_world_cam):
            return []

        def roi_features(self, index, image, boxes):
            return []

    p = badet.Pipeline(Empty(), camera=(721.5, 721.5, 609.6, 172.9), acceptance_chi2=0.0, mask_occluded=False,
                       subcell=False, constant_yaw_rate=False, upright=False)
    assert p is not None
    with pytest.raises(ValueError, match="acceptance_chi2"):
        badet.Pipeline(Empty(), camera=(721.5, 721.5, 609.6, 172.9), acceptance_chi2=-1.0)
    with pytest.raises(ValueError, match="tolerances must be >= 0"):
        badet.Pipeline(Empty(), camera=(721.5, 721.5, 609.6, 172.9), oba_function_tolerance=-1.0)
    with pytest.raises(ValueError, match="unknown name 'mask_ocluded'"):
        badet.Pipeline(Empty(), camera=(721.5, 721.5, 609.6, 172.9), mask_ocluded=True)


class VaryingScoreCar(MovingCar):
    """MovingCar with a different score in every frame."""

    def detect(self, index, image, T_world_cam):
        d = super().detect(index, image, T_world_cam)
        d["scores"] = np.array([0.3 + 0.05 * index])
        return d


@pytest.mark.parametrize("rule,half_window", [("max", -1), ("mean", -1), ("mean", 2), ("none", 3)])
def test_rescore_rules(rule, half_window):
    # confidence="none": the OBA stage keeps the detector's scores, so the rescored ones are known.
    _, r = run(VaryingScoreCar(), rescore=rule, rescore_half_window=half_window, confidence="none")
    frames = [f for f, s in enumerate(r["stages"][2]) if len(s["scores"])]
    assert frames == list(range(12))
    own = np.array([r["stages"][2][f]["scores"][0] for f in frames])
    np.testing.assert_allclose(own, 0.3 + 0.05 * np.arange(12))
    got = np.array([r["stages"][3][f]["scores"][0] for f in frames])
    if rule == "max":
        want = np.full(12, own.max())
    elif rule == "none":
        want = own
    else:
        w = half_window if half_window >= 0 else 100
        want = np.array([own[max(0, f - w):f + w + 1].mean() for f in frames])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # Online, frame f is emitted once frame f + 5 has arrived: a mean over at most 5 frames
    # either side is the offline one; the maximum is over the frames seen so far.
    online, _ = run(VaryingScoreCar(), rescore=rule, rescore_half_window=half_window, confidence="none")
    emitted = np.array([o["scores"][0] for o in online[5:]])
    if rule == "max":
        want_online = np.array([own[:f + 6].max() for f in range(7)])
    elif rule == "mean" and half_window < 0:
        want_online = np.array([own[:f + 6].mean() for f in range(7)])
    else:
        want_online = want[:7]
    np.testing.assert_allclose(emitted, want_online, rtol=1e-12)


def test_rescore_unknown_rule():
    with pytest.raises(ValueError, match="unknown rule 'median'"):
        badet.Pipeline(MovingCar(), camera=CAMERA, rescore="median")


def test_confidence_of_unrefined_boxes_follows_the_score():
    # refine=False: no box is replaced by OBA, so the OBA stage's confidence is a recalibration of
    # the detector's score alone: different from it, in the same order.
    _, r = run(VaryingScoreCar(), refine=False)
    own = np.array([f["scores"][0] for f in r["stages"][0]])
    conf = np.array([f["scores"][0] for f in r["stages"][2]])
    assert np.all(np.diff(own) > 0) and np.all(np.diff(conf) > 0)
    assert np.abs(conf - own).max() > 1e-3
    _, r_none = run(VaryingScoreCar(), refine=False, confidence="none")
    np.testing.assert_array_equal(np.array([f["scores"][0] for f in r_none["stages"][2]]), own)
    with pytest.raises(ValueError, match="confidence"):
        badet.Pipeline(VaryingScoreCar(), camera=CAMERA, confidence="oracle")


def test_roi_features_dict_with_pooled_boxes():
    # The dict form: the grid covers the returned boxes, not the asked ones.
    class Pooled(MovingCar):
        def __init__(self, boxes2d=None):
            super().__init__()
            self.pooled = boxes2d

        def roi_features(self, index, image, boxes2d):
            f = super().roi_features(index, image, boxes2d)
            return {"features": f, "boxes2d": boxes2d if self.pooled is None else self.pooled}

    _, a = run(MovingCar())
    _, b = run(Pooled())
    for sa, sb in zip(a["stages"], b["stages"]):
        for fa, fb in zip(sa, sb):
            np.testing.assert_array_equal(fa["boxes"], fb["boxes"])
    with pytest.raises(ValueError, match=r"boxes2d'\]: expected shape \(1, 4\)"):
        run(Pooled(np.zeros((2, 4))))
    with pytest.raises(ValueError, match=r"boxes2d'\]\[0\]: RoiGrid: box.x2 must be >= box.x1"):
        run(Pooled(np.array([[10.0, 0.0, 5.0, 4.0]])))

    class NoFeaturesKey(MovingCar):
        def roi_features(self, index, image, boxes2d):
            return {"boxes2d": boxes2d}

    with pytest.raises(ValueError, match="must have 'features'"):
        run(NoFeaturesKey())


SIM_SEED, SIM_FRAMES = 3, 40


@pytest.fixture(scope="module")
def sim_sequence():
    return badet.sim.generate_sequence(SIM_SEED, num_frames=SIM_FRAMES), badet.sim.pipeline_detections(SIM_SEED, num_frames=SIM_FRAMES)


def run_on_sim(detector, seq, **options):
    K = seq["camera"]["K"]
    p = badet.Pipeline(detector, camera=(K[0][0], K[1][1], K[0][2], K[1][2]), **options)
    for image, T in zip(seq["images"], seq["T_world_cam"]):
        p.push(image, T)
    return p.finish()


def test_python_reference_detector_equals_the_cpp_one(sim_sequence):
    # The Python reference detector (boxes from the simulated detector, features from
    # badet.features.roi_features) through badet.Pipeline against the C++ ReferenceDetector that
    # badet.batch.run_sim_pipelines runs: the same boxes at every stage.
    seq, dets = sim_sequence
    seed, frames = SIM_SEED, SIM_FRAMES
    py = run_on_sim(badet.pipeline.ReferenceDetector(dets), seq)
    cpp = badet.batch.run_sim_pipelines([seed], num_threads=1, sequence_options={"num_frames": frames},
                                        evaluate=False)[0]
    assert py["stage_names"] == cpp["stage_names"]
    assert py["stats"]["keypoint_tracks"] == cpp["stats"]["keypoint_tracks"] > 0
    boxes = 0
    for sa, sb in zip(py["stages"], cpp["stages"]):
        assert len(sa) == len(sb) == frames
        for fa, fb in zip(sa, sb):
            np.testing.assert_allclose(fa["boxes"], fb["boxes"], rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(fa["scores"], fb["scores"], rtol=1e-9, atol=1e-9)
            boxes += len(fa["boxes"])
    assert boxes > 0


def test_static_test_solves_standing_objects_with_the_static_prior(sim_sequence):
    # static_test=True (the default): the tracklets whose detections stand still are solved with
    # OBA's static prior, the same ones as in the C++ pipeline; off, none is, and boxes differ.
    seq, dets = sim_sequence
    py = run_on_sim(badet.pipeline.ReferenceDetector(dets), seq)
    cpp = badet.batch.run_sim_pipelines([SIM_SEED], num_threads=1, sequence_options={"num_frames": SIM_FRAMES},
                                        evaluate=False)[0]
    off = run_on_sim(badet.pipeline.ReferenceDetector(dets), seq, static_test=False)
    n = py["stats"]["static_tracklets"]
    assert n == cpp["stats"]["static_tracklets"] == sum(t["static"] and t["accepted"] for t in py["tracklets"]) > 0
    assert off["stats"]["static_tracklets"] == 0 and not any(t["static"] for t in off["tracklets"])
    oba = py["stage_names"].index("+ OBA")
    moved = sum(not np.allclose(fa["boxes"], fb["boxes"]) for fa, fb in zip(py["stages"][oba], off["stages"][oba]))
    assert moved > 0
    with pytest.raises(ValueError, match="static_test"):
        run_on_sim(badet.pipeline.ReferenceDetector(dets), seq, static_test="yes")


def test_featuremetric_refinement_through_python_equals_the_cpp_one(sim_sequence):
    # featuremetric=True (the default): OBA's solution refined on the RoI features the Python
    # detector gave, the same boxes as the C++ pipeline with the option, other boxes than without.
    seq, dets = sim_sequence
    py = run_on_sim(badet.pipeline.ReferenceDetector(dets), seq, featuremetric=True)
    cpp = badet.batch.run_sim_pipelines([SIM_SEED], num_threads=1, sequence_options={"num_frames": SIM_FRAMES},
                                        pipeline_options={"featuremetric": True}, evaluate=False)[0]
    plain = run_on_sim(badet.pipeline.ReferenceDetector(dets), seq, featuremetric=False)
    n = py["stats"]["featuremetric_tracklets"]
    assert n == cpp["stats"]["featuremetric_tracklets"] == sum(t["featuremetric"] for t in py["tracklets"]) > 0
    assert plain["stats"]["featuremetric_tracklets"] == 0
    oba = py["stage_names"].index("+ OBA")
    for fa, fb in zip(py["stages"][oba], cpp["stages"][oba]):
        np.testing.assert_allclose(fa["boxes"], fb["boxes"], rtol=1e-9, atol=1e-9)
    moved = sum(not np.allclose(fa["boxes"], fb["boxes"]) for fa, fb in zip(py["stages"][oba], plain["stages"][oba]))
    assert moved > 0
    with pytest.raises(ValueError, match="featuremetric"):
        run_on_sim(badet.pipeline.ReferenceDetector(dets), seq, featuremetric="yes")


def test_reference_detector_needs_images_and_valid_boxes():
    dets = badet.sim.pipeline_detections(0, num_frames=2)
    with pytest.raises(ValueError, match="needs the frame's image"):
        p = badet.Pipeline(badet.pipeline.ReferenceDetector(dets), camera=CAMERA)
        p.push()
    with pytest.raises(ValueError, match="boxes"):
        badet.pipeline.ReferenceDetector(3)
    with pytest.raises(ValueError, match="rows and cols"):
        badet.pipeline.ReferenceDetector(dets, rows=0)
    with pytest.raises(ValueError, match="image: expected dtype float32 or float64"):
        badet.Pipeline(badet.pipeline.ReferenceDetector(dets), camera=CAMERA).push(np.zeros((20, 30), np.uint8))


def test_feature_rows_need_not_be_unit_vectors(sim_sequence):
    # The pipeline L2-normalises each cell's channels itself, so features scaled by any positive
    # factor per cell and frame give the result of the unit ones.
    class Scaled(badet.pipeline.ReferenceDetector):
        def roi_features(self, index, image, boxes2d):
            r = super().roi_features(index, image, boxes2d)
            f = r["features"]
            scale = np.random.default_rng(index).uniform(0.01, 100.0, size=(f.shape[0], 1) + f.shape[2:])
            return {"features": (f * scale).astype(np.float32), "boxes2d": r["boxes2d"]}

    seq, dets = sim_sequence
    a = run_on_sim(badet.pipeline.ReferenceDetector(dets), seq)
    b = run_on_sim(Scaled(dets), seq)
    assert a["stats"]["keypoint_tracks"] == b["stats"]["keypoint_tracks"] > 0
    # The same tracks; the boxes to the rounding of the float features (relative 1e-7, scaled and
    # normalised again) through OBA's featuremetric refinement, which works in float.
    for sa, sb in zip(a["stages"], b["stages"]):
        for fa, fb in zip(sa, sb):
            np.testing.assert_allclose(fa["boxes"], fb["boxes"], rtol=1e-5, atol=1e-5)
