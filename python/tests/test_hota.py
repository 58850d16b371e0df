"""HOTA against TrackEval (the metric authors' code, PyPI `trackeval`) on random sequences: every
field, per sequence and combined over sequences, and bad input."""

import numpy as np
import pytest

from badet import tracking

trackeval = pytest.importorskip("trackeval", reason="TrackEval (pip install --no-deps trackeval scipy) not installed")
from trackeval.metrics import HOTA  # noqa: E402


def random_sequence(rng, frames=30, num_gt=6, num_tr=8):
    """Objects and tracks that come and go, with overlaps that are often 0 and ids that switch."""
    gt_ids, tr_ids, sims = [], [], []
    for _ in range(frames):
        g = np.flatnonzero(rng.random(num_gt) < 0.6)
        t = np.flatnonzero(rng.random(num_tr) < 0.6)
        s = rng.random((len(g), len(t)))
        s[rng.random(s.shape) < 0.6] = 0.0
        gt_ids.append(g)
        tr_ids.append(t)
        sims.append(s)
    return {
        "num_timesteps": frames,
        "num_gt_ids": num_gt,
        "num_tracker_ids": num_tr,
        "num_gt_dets": int(sum(len(g) for g in gt_ids)),
        "num_tracker_dets": int(sum(len(t) for t in tr_ids)),
        "gt_ids": gt_ids,
        "tracker_ids": tr_ids,
        "similarity_scores": sims,
    }


def badet_input(seq):
    return {
        "num_gt_ids": seq["num_gt_ids"],
        "num_tracker_ids": seq["num_tracker_ids"],
        "gt_ids": [g.tolist() for g in seq["gt_ids"]],
        "tracker_ids": [t.tolist() for t in seq["tracker_ids"]],
        "similarity_scores": seq["similarity_scores"],
    }


FIELDS = {"hota": "HOTA", "deta": "DetA", "assa": "AssA", "detre": "DetRe", "detpr": "DetPr",
          "assre": "AssRe", "asspr": "AssPr", "loca": "LocA"}


@pytest.mark.parametrize("seed", range(20))
def test_hota_equals_trackeval_per_sequence(seed):
    seq = random_sequence(np.random.default_rng(seed))
    ours = tracking.evaluate_hota([badet_input(seq)])
    ref = HOTA().eval_sequence(seq)
    for k, name in FIELDS.items():
        assert ours[k] == pytest.approx(float(np.mean(ref[name])), abs=1e-12), k
    np.testing.assert_allclose(ours["hota_alpha"], ref["HOTA"], atol=1e-12)
    np.testing.assert_allclose(ours["assa_alpha"], ref["AssA"], atol=1e-12)


def test_hota_equals_trackeval_over_sequences():
    rng = np.random.default_rng(100)
    seqs = [random_sequence(rng, frames=int(rng.integers(1, 40))) for _ in range(6)]
    metric = HOTA()
    ref = metric.combine_sequences({str(k): metric.eval_sequence(s) for k, s in enumerate(seqs)})
    ours = tracking.evaluate_hota([badet_input(s) for s in seqs])
    for k, name in FIELDS.items():
        assert ours[k] == pytest.approx(float(np.mean(ref[name])), abs=1e-12), k


def test_hota_bad_input():
    seq = badet_input(random_sequence(np.random.default_rng(1), frames=3))
    f = next(k for k, g in enumerate(seq["gt_ids"]) if g)
    bad = dict(seq, gt_ids=[[99] * len(g) if k == f else g for k, g in enumerate(seq["gt_ids"])])
    with pytest.raises(ValueError, match="gt_ids out of range"):
        tracking.evaluate_hota([bad])
    with pytest.raises(ValueError, match="missing 'similarity_scores'"):
        tracking.evaluate_hota([{k: v for k, v in seq.items() if k != "similarity_scores"}])
    wrong = dict(seq, similarity_scores=[np.zeros((5, 5))] * 3)
    with pytest.raises(ValueError, match="expected shape"):
        tracking.evaluate_hota([wrong])
