"""Side-by-side, in one run: badet's tracker and assignment against the same algorithm written in
Python on filterpy's KalmanFilter and scipy's linear_sum_assignment (AB3DMOT's building blocks),
on the KITTI PointRCNN car detections. Prints frames/s of both, their ratio, how often the two
report the same (detection, id-partition) per frame, and assignment timings. Then the quality of
both on the same sequences: each writes KITTI tracking results (its filtered boxes, the matched
detections' 2D boxes and scores) and badet's KITTI evaluation scores them (sAMOTA, MOTA at 3D IoU
0.25, the figures AB3DMOT publishes; the evaluation is badet's, not AB3DMOT's).

Usage: PYTHONPATH=build/python python benchmarks/bench_tracker_python.py [--data DIR]
Needs: numpy, scipy, filterpy (pip install scipy filterpy).
"""

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

import badet
from badet import tracking


def wrap(a):
    return a - 2 * math.pi * math.floor((a + math.pi) / (2 * math.pi))


class PyTrack:
    def __init__(self, det, tid):
        kf = KalmanFilter(dim_x=10, dim_z=7)
        kf.F = np.eye(10)
        kf.F[0:3, 7:10] = np.eye(3)
        kf.H = np.zeros((7, 10))
        kf.H[:, :7] = np.eye(7)
        kf.P = np.diag([10.0] * 7 + [1e4] * 3)
        kf.Q = np.diag([1.0] * 7 + [0.01] * 3)
        kf.R = np.eye(7)
        kf.x[:7, 0] = det
        self.kf, self.id, self.hit_streak, self.tsu = kf, tid, 1, 0

    def predict(self):
        self.kf.predict()
        self.kf.x[3, 0] = wrap(self.kf.x[3, 0])
        if self.tsu > 0:
            self.hit_streak = 0
        self.tsu += 1

    def box(self):
        """The filtered state as a box (x, y, z, l, w, h, yaw)."""
        x = self.kf.x[:, 0]
        return np.array([x[0], x[1], x[2], x[4], x[5], x[6], x[3]])

    def update(self, box):
        z = box[[0, 1, 2, 6, 3, 4, 5]].copy()  # box (x, y, z, l, w, h, yaw) to state order
        d = wrap(z[3] - self.kf.x[3, 0])
        if abs(d) > math.pi / 2:
            d = wrap(d + math.pi)
        z[3] = self.kf.x[3, 0] + d  # so that z - Hx has the turned heading difference
        self.kf.update(z)
        self.kf.x[3, 0] = wrap(self.kf.x[3, 0])
        self.tsu = 0
        self.hit_streak += 1


def py_ab3dmot(frames, max_age=2, min_hits=3, thr=0.01):
    """AB3DMOT's first version with filterpy + scipy; IoU from badet.pairwise_iou."""
    tracks, next_id, out = [], 1, []
    for k, dets in enumerate(frames, start=1):
        for t in tracks:
            t.predict()
        matched = {}
        if tracks and len(dets):
            pred = np.array([np.r_[t.kf.x[:3, 0], np.maximum(t.kf.x[4:7, 0], 1e-3), t.kf.x[3, 0]] for t in tracks])
            iou = badet.pairwise_iou(pred, dets, metric="iou_3d")
            rows, cols = linear_sum_assignment(-iou)
            matched = {c: r for r, c in zip(rows, cols) if iou[r, c] >= thr}
        for c, r in matched.items():
            tracks[r].update(dets[c])
        det_of = {r: c for c, r in matched.items()}  # track index -> its detection this frame
        # boxes are (x, y, z, l, w, h, yaw); the state is (x, y, z, yaw, l, w, h)
        for c in range(len(dets)):
            if c not in matched:
                det_of[len(tracks)] = c
                tracks.append(PyTrack(dets[c][[0, 1, 2, 6, 3, 4, 5]], next_id))
                next_id += 1
        frame_out = []
        for i, t in enumerate(tracks):
            if t.tsu == 0 and (t.hit_streak >= min_hits or k <= min_hits):
                frame_out.append((det_of[i], t.id, t.box()))
        out.append(frame_out)
        tracks = [t for t in tracks if t.tsu < max_age]
    return out


def evaluate_quality(data, seqs, names, box2d, py_results):
    """Writes both trackers' KITTI results and scores them with badet's KITTI evaluation."""
    labels = [str(data / "label_02" / f"{n}.txt") for n in names]
    if not all(Path(f).is_file() for f in labels):
        print("quality: ground-truth labels not found, skipped")
        return
    with tempfile.TemporaryDirectory() as tmp:
        files = {"badet": [], "filterpy + scipy": []}
        for s, (boxes, scores) in enumerate(seqs):
            rows = {k: {"frame": [], "id": [], "box2d": [], "box3d": [], "score": []} for k in files}
            tr = badet.Tracker()
            for k, (b, sc) in enumerate(zip(boxes, scores)):
                tr.update(b, sc)
                out = tr.tracks()
                reported = [(int(d), int(t), bx) for d, t, bx in zip(out["detections"], out["ids"], out["boxes"])]
                for name, frame_rows in (("badet", reported), ("filterpy + scipy", py_results[s][k])):
                    r = rows[name]
                    for d, t, bx in frame_rows:
                        r["frame"].append(k)
                        r["id"].append(t)
                        r["box2d"].append(box2d[s][k][d])
                        r["box3d"].append(bx)
                        r["score"].append(sc[d])
            for name, r in rows.items():
                path = os.path.join(tmp, f"{name.split()[0]}_{names[s]}.txt")
                tracking.write_kitti_tracking_results(
                    path, r["frame"], r["id"], np.array(r["box2d"]).reshape(-1, 4),
                    np.array(r["box3d"]).reshape(-1, 7), np.array(r["score"]))
                files[name].append(path)
        print("quality, all sequences, 3D IoU 0.25 (badet's KITTI evaluation):")
        for name, result_files in files.items():
            e = tracking.evaluate_kitti_mot(labels, result_files)
            b = e["best"]
            print(f"  {name:17s} sAMOTA {100 * e['samota']:6.2f}  AMOTA {100 * e['amota']:6.2f}  MOTA {100 * b['mota']:6.2f}"
                  f"  MOTP {100 * b['motp']:6.2f}  FP {b['fp']:5d}  FN {b['fn']:5d}  IDS {b['id_switches']:3d}  FRAG {b['fragments']:3d}")


def main():
    ap = argparse.ArgumentParser()
    default = Path(os.environ.get("BADET_DATA_DIR", Path(__file__).resolve().parents[2] / "shared" / "data"))
    ap.add_argument("--data", type=Path, default=default / "kitti-tracking")
    args = ap.parse_args()
    det_dir = args.data / "detections" / "pointrcnn_Car"
    seqs, names, box2d = [], [], []
    for f in sorted(det_dir.glob("*.txt")):
        d = tracking.read_kitti_detections(str(f))
        n = int(d["frame"].max()) + 1
        seqs.append([np.ascontiguousarray(d["box3d"][d["frame"] == k]) for k in range(n)])
        seqs[-1] = (seqs[-1], [np.ascontiguousarray(d["score"][d["frame"] == k]) for k in range(n)])
        names.append(f.stem)
        box2d.append([np.ascontiguousarray(d["box2d"][d["frame"] == k]) for k in range(n)])
    frames = sum(len(s[0]) for s in seqs)

    def run_badet():
        outs = []
        for boxes, scores in seqs:
            tr = badet.Tracker()
            for b, s in zip(boxes, scores):
                ids = tr.update(b, s)
                outs.append(sorted((int(i), int(t)) for i, t in enumerate(ids) if t > 0))
        return outs

    py_results = []

    def run_python():
        outs = []
        for boxes, _ in seqs:
            py_results.append(py_ab3dmot(boxes))
            for fo in py_results[-1]:
                outs.append(sorted((d, t) for d, t, _ in fo))
        return outs

    t0 = time.perf_counter()
    a = run_badet()
    t1 = time.perf_counter()
    b = run_python()
    t2 = time.perf_counter()
    same = sum(1 for x, y in zip(a, b) if x == y)
    print(f"{frames} frames in {len(seqs)} sequences")
    print(f"badet.Tracker (from Python):       {frames / (t1 - t0):10.0f} frames/s")
    print(f"filterpy + scipy (same algorithm): {frames / (t2 - t1):10.0f} frames/s")
    print(f"ratio: {(t2 - t1) / (t1 - t0):.1f}x; frames with identical (detection, id) output: {same}/{frames}")

    evaluate_quality(args.data, seqs, names, box2d, py_results)

    rng = np.random.default_rng(0)
    for n in (10, 50, 200):
        c = rng.random((n, n))
        reps = max(3, 2000 // n)
        t0 = time.perf_counter()
        for _ in range(reps):
            r1, c1 = tracking.linear_assignment(c)
        t1 = time.perf_counter()
        for _ in range(reps):
            r2, c2 = linear_sum_assignment(c)
        t2 = time.perf_counter()
        assert abs(c[r1, c1].sum() - c[r2, c2].sum()) < 1e-9
        print(f"assignment {n:3d}x{n:<3d}: badet {1e6 * (t1 - t0) / reps:8.1f} us, scipy {1e6 * (t2 - t1) / reps:8.1f} us "
              "(same optimal cost)")


if __name__ == "__main__":
    main()
