"""badet's RANSAC beside PoseLib and pycolmap (PyPI) on the real pairs, in one run.

    python examples/ransac_eval/ransac_peers.py [DATA] [--threshold 3] [--seeds 20] [--json]

DATA is laid out like ../shared/data/ransac (homography/, fundamental/; rows "xA yA 1 xB yB 1
label"). Every method sees only the putative matches (label 0) with the same inlier threshold
(px), confidence 0.999 and at most 10000 iterations; the peers keep their own other defaults
(both run at least 1000 iterations). The hand-annotated correspondences (label 1) score the
model as examples/ransac_eval/ransac_eval.cpp does:
  - homography: the mean A-to-B transfer error |x_B - pi(H x_A)|, px;
  - fundamental: the mean symmetric epipolar distance (d(x_B, F x_A) + d(x_A, F^T x_B)) / 2, px.
A method that returns no model scores infinity on that pair. A method's error on a pair is the mean
over --seeds sampler seeds (0, 1, ...; every method has one): on pairs with several near-equal optima
one seed's result is a draw. Times are the first seed's. Needs `pip install poselib pycolmap`.
"""

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np

import badet

try:
    import poselib
    import pycolmap
except ImportError as e:  # pragma: no cover - a peer missing is a usage error
    sys.exit(f"ransac_peers: {e}; install the peers with: pip install poselib pycolmap")


def read_pair(pts_file):
    rows = np.loadtxt(pts_file)
    model = np.loadtxt(str(pts_file).replace("_pts.txt", "_model.txt"))
    putative, truth = rows[rows[:, 6] == 0], rows[rows[:, 6] == 1]
    return putative[:, 0:2], putative[:, 3:5], truth[:, 0:2], truth[:, 3:5], model


def transfer_error(H, a, b):
    if H is None or not np.all(np.isfinite(H)):
        return math.inf
    p = np.c_[a, np.ones(len(a))] @ H.T
    return float(np.mean(np.linalg.norm(p[:, :2] / p[:, 2:3] - b, axis=1)))


def epipolar_error(F, a, b):
    if F is None or not np.all(np.isfinite(F)):
        return math.inf
    ha, hb = np.c_[a, np.ones(len(a))], np.c_[b, np.ones(len(b))]
    la, lb = ha @ F.T, hb @ F  # lines in B (F x_A) and in A (F^T x_B)
    r = np.abs(np.sum(hb * la, axis=1))
    d = 0.5 * (r / np.hypot(la[:, 0], la[:, 1]) + r / np.hypot(lb[:, 0], lb[:, 1]))
    return float(np.mean(d))


def methods(kind, threshold):
    """name -> f(a, b, seed) returning the model (3 x 3) or None."""
    badet_find = badet.ransac.find_homography if kind == "homography" else badet.ransac.find_fundamental
    ransac = {"max_iterations": 10000, "success_prob": 0.999}

    def colmap_options(seed):
        return pycolmap.RANSACOptions(max_error=threshold, confidence=0.999, max_num_trials=10000, random_seed=seed)

    def poselib_h(a, b, seed):
        H, _ = poselib.estimate_homography(a, b, {**ransac, "seed": seed, "max_reproj_error": threshold})
        return H

    def poselib_f(a, b, seed):
        F, _ = poselib.estimate_fundamental(a, b, {**ransac, "seed": seed, "max_epipolar_error": threshold})
        return F

    def colmap_h(a, b, seed):
        r = pycolmap.estimate_homography_matrix(a, b, colmap_options(seed))
        return None if r is None else r["H"]

    def colmap_f(a, b, seed):
        r = pycolmap.estimate_fundamental_matrix(a, b, colmap_options(seed))
        return None if r is None else r["F"]

    default = "msac" if kind == "homography" else "magsac"
    return {
        f"badet default ({default})": lambda a, b, seed: badet_find(a, b, threshold=threshold, seed=seed)[0],
        "badet msac": lambda a, b, seed: badet_find(a, b, threshold=threshold, scoring="msac", seed=seed)[0],
        "badet magsac": lambda a, b, seed: badet_find(a, b, threshold=threshold, scoring="magsac", seed=seed)[0],
        f"PoseLib {poselib.__version__}": poselib_h if kind == "homography" else poselib_f,
        f"pycolmap {pycolmap.__version__}": colmap_h if kind == "homography" else colmap_f,
    }


def run_kind(folder, kind, threshold, seeds):
    score = transfer_error if kind == "homography" else epipolar_error
    pairs = sorted(pathlib.Path(folder).glob("*_pts.txt"))
    out = {}
    for name, f in methods(kind, threshold).items():
        errors, seconds = {}, []
        for p in pairs:
            a, b, ga, gb, _ = read_pair(p)
            t0 = time.perf_counter()
            model = f(a, b, 0)
            seconds.append(time.perf_counter() - t0)
            e = [score(model, ga, gb)] + [score(f(a, b, s), ga, gb) for s in range(1, seeds)]
            errors[p.name.replace("_pts.txt", "")] = float(np.mean(e))
        e = np.array(list(errors.values()))
        out[name] = {"mean": float(np.mean(e)), "median": float(np.median(e)), "mean_ms": 1e3 * float(np.mean(seconds)),
                     "pairs": errors}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = pathlib.Path(__file__).resolve().parents[2].parent / "shared" / "data" / "ransac"
    ap.add_argument("data", nargs="?", default=str(default))
    ap.add_argument("--threshold", type=float, default=3.0, help="inlier threshold, px, for every method")
    ap.add_argument("--seeds", type=int, default=20, help="seeds per method and pair; the error is their mean")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not pathlib.Path(args.data).is_dir():
        print(f"ransac_peers: no data at {args.data}", file=sys.stderr)
        return 2
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    result = {k: run_kind(pathlib.Path(args.data) / k, k, args.threshold, args.seeds) for k in ("homography", "fundamental")}
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for kind, res in result.items():
        names = list(next(iter(res.values()))["pairs"])
        print(f"\n{kind}: error per pair, px, mean over {args.seeds} seeds (threshold {args.threshold})")
        print(f"{'pair':<16}" + "".join(f"{m:>22}" for m in res))
        for n in names:
            print(f"{n:<16}" + "".join(f"{res[m]['pairs'][n]:>22.3f}" for m in res))
        for stat in ("mean", "median", "mean_ms"):
            print(f"{stat:<16}" + "".join(f"{res[m][stat]:>22.3f}" for m in res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
