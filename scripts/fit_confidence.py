"""Fits the pipeline's box confidence (include/badet/pipeline/confidence.hpp) on training seeds.

    build/dev/examples/badet_demo/badet_demo --seeds 100-139 --confidence none --dump-boxes train.csv
    python scripts/fit_confidence.py train.csv [--check held_out.csv ...]

Two models with the same features are fitted: the OBA stage's, whose score input is the box's
own first-stage score, and the rescoring stage's, whose score input is the rescored first-stage
score (column score_rescored, the rescoring stage's score of a run with --confidence none).

The confidence of a box of the OBA stage is a logistic model of the probability that the box
overlaps its object's ground truth by IoU >= 0.7 (the benchmark's AP70 criterion), from evidence
the pipeline has for every box (confidence.hpp lists the features). It is fitted by maximum
likelihood (Newton's method, a small ridge penalty so that a feature absent from the data cannot
diverge) on sequences used for nothing else: seeds 100-139 of the fixed benchmark's generator,
disjoint from the benchmark's seeds 0-19 and the held-out 20-39. `--check` prints the log loss and
the ranking quality (area under the ROC curve) of the fitted model against the first-stage score
on other files, without fitting on them. Prints the coefficients as confidence.hpp writes them.
"""

import argparse
import csv
import math
import sys

import numpy as np

# The order of ConfidenceModel's weights in confidence.hpp.
FEATURES = ["bias", "score_logit", "accepted", "accepted_x_score_logit", "accepted_x_log_observations",
            "accepted_x_depth_shift", "accepted_x_log_frames", "accepted_x_log_sigma_z"]
IOU_THRESHOLD = 0.7
RIDGE = 1e-3


def logit(p):
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return np.log(p / (1 - p))


def read(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"fit_confidence: no rows in {path}")
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    return col


def features(c, score="score"):
    """The design matrix, one row per box, columns as FEATURES (confidence.hpp computes the same)."""
    acc = c["accepted"]
    s = logit(c[score])
    sigma_z = np.where(np.isfinite(c["sigma_z"]) & (c["sigma_z"] > 0), c["sigma_z"], np.nan)
    if np.isnan(sigma_z).any():
        sys.exit("fit_confidence: boxes without a depth sigma (the model needs the detector's sigma_z)")
    shift = np.abs(c["z_refined"] - c["z_first_stage"]) / sigma_z
    return np.column_stack([np.ones_like(s), s, acc, acc * s, acc * np.log1p(c["frame_observations"]),
                            acc * shift, acc * np.log(np.maximum(c["tracklet_frames"], 1)),
                            acc * np.log(np.maximum(sigma_z, 1e-6))])


def labels(c):
    # A box of an accepted tracklet is judged as refined, any other as its tracked box, which the
    # dump gives as iou_refined too (the pipeline's refined box is the tracked one then).
    return (c["iou_refined"] >= IOU_THRESHOLD).astype(float)


def fit(X, y):
    w = np.zeros(X.shape[1])
    for it in range(100):
        p = 1 / (1 + np.exp(-(X @ w)))
        g = X.T @ (p - y) + RIDGE * len(y) * w
        H = (X * (p * (1 - p))[:, None]).T @ X + RIDGE * len(y) * np.eye(X.shape[1])
        step = np.linalg.solve(H, g)
        w -= step
        print(f"newton {it + 1}: |step| {np.linalg.norm(step):.3e}", file=sys.stderr)
        if np.linalg.norm(step) < 1e-10:
            break
    return w


def log_loss(p, y):
    p = np.clip(p, 1e-12, 1 - 1e-12)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def auc(score, y):
    """Area under the ROC curve (the probability that a positive outranks a negative), ties half."""
    order = np.argsort(score, kind="mergesort")
    ranks = np.empty(len(score))
    s = score[order]
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1
        i = j + 1
    npos = y.sum()
    nneg = len(y) - npos
    return float((ranks[y == 1].sum() - npos * (npos + 1) / 2) / (npos * nneg))


def report(name, c, w, score):
    X, y = features(c, score), labels(c)
    p = 1 / (1 + np.exp(-(X @ w)))
    print(f"{name} ({score}): {len(y)} boxes, {int(y.sum())} with IoU >= {IOU_THRESHOLD}; log loss "
          f"{log_loss(p, y):.4f}; AUC model {auc(p, y):.4f} against the score alone {auc(c[score], y):.4f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("train", nargs="+", help="CSV files of badet_demo --dump-boxes on training seeds")
    ap.add_argument("--check", nargs="*", default=[], help="CSV files to evaluate the fitted model on")
    args = ap.parse_args()
    cols = [read(p) for p in args.train]
    c = {k: np.concatenate([x[k] for x in cols]) for k in cols[0]}
    checks = [(path, read(path)) for path in args.check]
    ok = True
    for score, member in (("score", "weights"), ("score_rescored", "rescored_weights")):
        w = fit(features(c, score), labels(c))
        report("train", c, w, score)
        for path, cc in checks:
            report(path, cc, w, score)
        print(f"{member} (" + ", ".join(FEATURES) + "):")
        print("{" + ", ".join(f"{v:.6g}" for v in w) + "}")
        ok = ok and all(math.isfinite(v) for v in w)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
