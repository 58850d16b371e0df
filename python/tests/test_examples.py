"""Every script in python/examples/ runs as a test (a new script is picked up by itself); a script
whose optional engine is not installed is skipped (scripts/test.sh runs this file under a Python
with torch too, so that no script is skipped there). The training script's --mini run exits 1
unless its validation loss falls by 25 %. The Dask example's table must equal one
process's run of badet.batch over the same seeds."""

import json
import pathlib
import subprocess
import sys

import pytest

import badet

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
# Per script: the modules it needs (skipped without them) and fast arguments for the test.
NEEDS = {
    "torch_featuremetric_loss.py": (["torch"], []),
    "train_roi_features.py": (["torch"], ["--mini", "--threads", "1"]),
    "learned_vs_classical.py": (["torch"], ["--seeds", "3", "--frames", "30"]),
    "distributed_dask.py": (["dask", "distributed"], ["--seeds", "0-3", "--frames", "10", "--workers", "2"]),
}


def scripts():
    return sorted(p.name for p in EXAMPLES.glob("*.py"))


def test_examples_found():
    assert "distributed_dask.py" in scripts() and "torch_featuremetric_loss.py" in scripts()


@pytest.mark.parametrize("script", scripts())
def test_example_runs(script, tmp_path):
    modules, args = NEEDS.get(script, ([], []))
    for m in modules:
        pytest.importorskip(m)
    if script == "distributed_dask.py":
        args = args + ["--json", str(tmp_path / "out.json")]
    r = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True,
                       timeout=900, cwd=tmp_path)
    assert r.returncode == 0, f"{script} failed:\n{r.stdout}\n{r.stderr}"
    if script == "distributed_dask.py":
        check_dask_result(json.loads((tmp_path / "out.json").read_text()))


def check_dask_result(out):
    """The distributed table equals a local badet.batch run pooled by ApEvaluator, in seed order."""
    assert out["seeds"] == [0, 1, 2, 3]
    runs = badet.batch.run_sim_pipelines(out["seeds"], num_threads=2, sequence_options={"num_frames": out["frames"]},
                                         evaluate=False)
    assert out["stage_names"] == runs[0]["stage_names"]
    for s, remote in enumerate(out["ap"]):
        ev = badet.evaluation.ApEvaluator()
        for run in runs:
            for o, gt in zip(run["stages"][s], run["ground_truth"]):
                ev.add_frame(o["boxes"], o["scores"], gt["boxes"], gt["ignore"])
        local = ev.result()
        assert local["num_detections"] == remote["num_detections"] > 0
        for band_local, band_remote in zip(local["bands"] + [local["overall"]], remote["bands"] + [remote["overall"]]):
            for key in ("ap", "aph"):  # exact, NaN for a band without ground truth
                assert band_local[key] == pytest.approx(band_remote[key], rel=0, abs=0, nan_ok=True)
            for key in ("num_gt", "tp", "fp"):
                assert band_local[key] == band_remote[key]
