"""badet.learned: the RoI feature network, its training with the featuremetric OBA loss and its
detector for badet.Pipeline. Needs torch: scripts/test.sh runs this file with a Python that has
it (TORCH_PYTHON, scripts/setup.sh), so it is never skipped there."""

import importlib.util
import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import badet  # noqa: E402
from badet import learned  # noqa: E402

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def frame():
    seq = badet.sim.generate_sequence(0, frames=[30])
    dets = badet.sim.simulate_detections(0, frames=[30])[0]
    return seq["images"][0], dets["box2d"]


def test_boxes_are_clipped_as_the_reference_detector_clips_them(frame):
    image, boxes = frame
    extra = np.array([[-50.0, -20, 30, 40], [1200, 300, 1300, 400], [1250, 10, 1260, 20], [5, 380, 40, 390]])
    boxes = np.vstack([boxes, extra])
    ours = learned.clip_roi_boxes(boxes, image.shape[1], image.shape[0])
    cpp = badet.features.roi_features(image, boxes)["boxes2d"]  # badet::clip_roi_box
    np.testing.assert_array_equal(ours, cpp)
    with pytest.raises(ValueError, match="finite"):
        learned.clip_roi_boxes(np.array([[0.0, 0, np.nan, 5]]), 100, 100)


@pytest.mark.parametrize("box", [[100.0, 60, 132, 84], [40.0, 50, 360, 290], [210.5, 101.25, 227.75, 113.0]])
def test_patches_sample_the_image_where_the_cells_are(box):
    # On a linear ramp every level of the box-filter pyramid is the ramp at its pixel centres, so
    # bilinear samples are the ramp at the sample points: x1 - m cw + (j + 0.5) cw / s.
    H, W = 400, 480
    y, x = np.mgrid[0:H, 0:W] + 0.5
    image = (0.1 + 0.0011 * x + 0.0007 * y).astype(np.float32)
    rows, cols, s, m = learned.ROWS, learned.COLS, learned.SAMPLES_PER_CELL, learned.MARGIN_CELLS
    patch = learned.crop_rois(image, np.array([box]), rows, cols)[0, 0].numpy()
    x1, y1, x2, y2 = box
    cw, ch = (x2 - x1) / cols, (y2 - y1) / rows
    xs = x1 - m * cw + (np.arange((cols + 2 * m) * s) + 0.5) * cw / s
    ys = y1 - m * ch + (np.arange((rows + 2 * m) * s) + 0.5) * ch / s
    ramp = 0.1 + 0.0011 * xs[None, :] + 0.0007 * ys[:, None]
    expected = (ramp - ramp.mean()) / (ramp.std(ddof=1) + 0.02)
    np.testing.assert_allclose(patch, expected, atol=2e-3)


def test_extractor_shapes_and_torchscript_equal_to_python(frame, tmp_path):
    image, boxes = frame
    torch.manual_seed(0)
    net = learned.RoiFeatureNet(channels=8, width=8)
    path = tmp_path / "x.pt"
    learned.export_extractor(net, path)
    scripted = learned.load_extractor(path)
    a = learned.roi_features(scripted, image, boxes)
    b = learned.roi_features(learned.RoiFeatureExtractor(net), image, boxes)
    assert a["features"].shape == (len(boxes), 8, learned.ROWS, learned.COLS)
    assert a["features"].dtype == np.float32
    np.testing.assert_allclose(a["features"], b["features"], atol=1e-6)
    np.testing.assert_array_equal(a["boxes2d"], learned.clip_roi_boxes(boxes, image.shape[1], image.shape[0]))
    empty = learned.roi_features(scripted, image, np.zeros((0, 4)))
    assert empty["features"].shape == (0, 8, learned.ROWS, learned.COLS)
    # Another grid: the same network on (rows, cols) cells of the box; the own grid through
    # features_on_grid is forward itself.
    own = learned.roi_features(scripted, image, boxes, grid=(learned.ROWS, learned.COLS))
    np.testing.assert_array_equal(own["features"], a["features"])
    fine = learned.roi_features(scripted, image, boxes, grid=(30, 7))
    assert fine["features"].shape == (len(boxes), 8, 30, 7)
    np.testing.assert_allclose(fine["features"], learned.roi_features(learned.RoiFeatureExtractor(net), image, boxes,
                                                                      grid=(30, 7))["features"], atol=1e-6)
    assert learned.roi_features(scripted, image, np.zeros((0, 4)), grid=(5, 6))["features"].shape == (0, 8, 5, 6)


def test_bad_input_gives_clear_errors(frame, tmp_path):
    image, boxes = frame
    ex = learned.load_extractor()
    with pytest.raises(ValueError, match="dtype"):
        learned.roi_features(ex, (image * 255).astype(np.uint8), boxes)
    with pytest.raises(ValueError, match="non-finite"):
        bad = image.copy()
        bad[3, 4] = np.nan
        learned.roi_features(ex, bad, boxes)
    with pytest.raises(ValueError, match="shape"):
        learned.roi_features(ex, image[None], boxes)
    with pytest.raises(ValueError, match=r"\(M, 4\)"):
        learned.roi_features(ex, image, boxes[:, :3])
    with pytest.raises(ValueError, match="non-finite"):
        learned.roi_features(ex, image, np.array([[0.0, 0, np.inf, 5]]))
    for grid in ((0, 5), (3,), (2.5, 4), "12x16", (True, 4)):
        with pytest.raises(ValueError, match="grid"):
            learned.roi_features(ex, image, boxes, grid=grid)

    class OwnGridOnly(torch.nn.Module):  # an extractor exported without features_on_grid
        def __init__(self):
            super().__init__()
            self.rows, self.cols, self.channels = 2, 2, 1

        def forward(self, image: torch.Tensor, boxes2d: torch.Tensor):
            return torch.zeros(boxes2d.shape[0], 1, 2, 2), boxes2d

    old = torch.jit.script(OwnGridOnly())
    assert learned.roi_features(old, image, boxes)["features"].shape == (len(boxes), 1, 2, 2)
    with pytest.raises(ValueError, match="features_on_grid"):
        learned.roi_features(old, image, boxes, grid=(3, 3))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="junk.pt"):
        learned.load_extractor(junk)
    with pytest.raises(ValueError, match="missing.pt"):
        learned.LearnedDetector([], tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="needs the frame's image"):
        learned.LearnedDetector([]).roi_features(0, None, boxes)


def test_learned_detector_runs_the_pipeline():
    seed, frames = 3, 40
    seq = badet.sim.generate_sequence(seed, num_frames=frames)
    dets = badet.sim.pipeline_detections(seed, num_frames=frames)
    K = seq["camera"]["K"]
    lengths = {}
    for continue_tracks in (True, False):
        p = badet.Pipeline(learned.LearnedDetector(dets), camera=(K[0][0], K[1][1], K[0][2], K[1][2]),
                           continue_tracks=continue_tracks)
        for image, T in zip(seq["images"], seq["T_world_cam"]):
            p.push(image, T)
        r = p.finish()
        assert r["stats"]["keypoint_tracks"] > 0
        assert r["stats"]["mean_keypoint_track_length"] > 2
        assert r["stats"]["refined_tracklets"] > 0
        assert all(len(stage) == frames for stage in r["stages"])
        lengths[continue_tracks] = r["stats"]["mean_keypoint_track_length"]
    # The top k spent on the cells the tracklet already follows gives longer tracks
    # (docs/features.md, "Track continuation").
    assert lengths[True] > 1.1 * lengths[False]


def test_committed_extractor_finds_more_true_correspondences_than_the_descriptor():
    # On a validation seed (not trained on): the share of the cells with a ground-truth partner
    # whose most similar cell in the other box is that partner, for the committed network, the
    # classical descriptor on the same boxes and an untrained network.
    train = load_example("train_roi_features")
    describe = lambda image, boxes: badet.features.roi_features(image, boxes)["features"]
    patches, pairs, classical = train.build_set([2001], 3, [1, 4], learned.ROWS, learned.COLS, 10,
                                                lambda msg: None, describe=describe)
    assert len(pairs) > 20
    everything = {k: k for k in range(len(patches))}
    ex = learned.load_extractor()
    with torch.no_grad():
        _, learned_top1 = train.pair_scores(ex.net(patches), everything, pairs)
        _, classical_top1 = train.pair_scores(classical, everything, pairs)
        torch.manual_seed(0)
        untrained = learned.RoiFeatureNet(channels=ex.channels, width=int(ex.net.width))
        _, untrained_top1 = train.pair_scores(untrained(patches), everything, pairs)
    assert learned_top1 > classical_top1 + 0.02
    assert learned_top1 > untrained_top1 + 0.2


def test_cpp_features_equal_the_python_ones(tmp_path):
    # examples/learned_features_torch (libtorch, badet::torch_backend::TorchRoiFeatures) on a
    # simulated frame against badet.learned on the same frame and boxes. scripts/test.sh builds it
    # and names its build folder in BADET_BUILD_DIR.
    build = os.environ.get("BADET_BUILD_DIR")
    exe = pathlib.Path(build or ".") / "examples" / "learned_features_torch"
    if not build or not exe.exists():
        pytest.skip("set BADET_BUILD_DIR to a build folder with examples/learned_features_torch (scripts/test.sh does)")
    out = tmp_path / "features.json"
    seq = badet.sim.generate_sequence(0, frames=[30])
    dets = badet.sim.simulate_detections(0, frames=[30])[0]
    # The extractor's own grid and another one (features_on_grid, as kitti_frames_match uses it).
    for grid in (None, (20, 30)):
        args = [] if grid is None else ["--rows", str(grid[0]), "--cols", str(grid[1])]
        r = subprocess.run([str(exe), "--seed", "0", "--frame", "30", "--repeat", "1", "--json", str(out), *args],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        cpp = json.loads(out.read_text())
        np.testing.assert_array_equal(np.array(cpp["boxes2d"]), dets["box2d"])
        py = learned.roi_features(learned.load_extractor(), seq["images"][0], dets["box2d"], grid=grid)
        np.testing.assert_array_equal(np.array(cpp["clipped"]), py["boxes2d"])
        M, C, R, S = py["features"].shape
        assert (R, S) == (grid or (learned.ROWS, learned.COLS))
        cpp_features = np.array(cpp["features"], dtype=np.float32).reshape(M, R * S, C)
        py_rows = py["features"].reshape(M, C, R * S).transpose(0, 2, 1)
        np.testing.assert_allclose(cpp_features, py_rows, rtol=0, atol=1e-5)


def test_public_names_have_docstrings():
    for name in learned.__all__:
        obj = getattr(learned, name)
        if callable(obj):
            assert len((obj.__doc__ or "").strip()) > 5, f"badet.learned.{name} has no docstring"
    assert (learned.__doc__ or "").strip()
