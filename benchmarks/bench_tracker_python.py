"""Side-by-side, in one run: badet's tracker against AB3DMOT v1's algorithm written in Python on
filterpy's KalmanFilter and scipy's linear_sum_assignment (AB3DMOT's building blocks), on the KITTI
PointRCNN car detections. The Python tracker follows AB3DMOT v1's rules (docs/tracking.md, "The
ab3dmot preset"); badet runs them with preset="ab3dmot", and its default beside them. Prints
frames/s of each, the ratios, how many frames the preset and the Python tracker report the same
(id, box) rows, and assignment timings; then both trackers' KITTI results (their filtered boxes,
the matched detections' 2D boxes and scores) scored by badet's KITTI evaluation.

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
    """To (-pi, pi], badet's range (AB3DMOT's is [-pi, pi); only a heading of exactly pi differs)."""
    return -(((-a + math.pi) % (2 * math.pi)) - math.pi)


class PyTrack:
    """One AB3DMOT v1 track: state (x, bottom y, z, yaw, l, w, h, vx, vy, vz)."""

    def __init__(self, z, tid, score, det):
        kf = KalmanFilter(dim_x=10, dim_z=7)
        kf.F = np.eye(10)
        kf.F[0:3, 7:10] = np.eye(3)
        kf.H = np.zeros((7, 10))
        kf.H[:, :7] = np.eye(7)
        kf.P = np.diag([10.0] * 7 + [1e4] * 3)
        kf.Q = np.diag([1.0] * 7 + [0.01] * 3)
        kf.R = np.eye(7)
        kf.x[:7, 0] = z
        self.kf, self.id, self.hits, self.tsu = kf, tid, 1, 0
        self.score, self.det = score, det

    def predict(self):
        self.kf.predict()
        self.kf.x[3, 0] = wrap(self.kf.x[3, 0])
        self.tsu += 1

    def box(self):
        """The state as a badet box (x, y, z, l, w, h, yaw), y the geometric centre."""
        x = self.kf.x[:, 0]
        h = max(x[6], 1e-3)
        return np.array([x[0], x[1] - h / 2, x[2], max(x[4], 1e-3), max(x[5], 1e-3), h, x[3]])

    def update(self, z, score, det):
        d = wrap(z[3] - self.kf.x[3, 0])
        if abs(d) > math.pi / 2:  # AB3DMOT v1 turns the track towards the detection's side
            self.kf.x[3, 0] = wrap(self.kf.x[3, 0] + math.pi)
            d = wrap(z[3] - self.kf.x[3, 0])
        z = z.copy()
        z[3] = self.kf.x[3, 0] + d
        self.kf.update(z)
        self.kf.x[3, 0] = wrap(self.kf.x[3, 0])
        self.tsu, self.score, self.det = 0, score, det
        self.hits += 1


def measurement(b):
    """badet box (x, y, z, l, w, h, yaw) to AB3DMOT's measurement (x, bottom y, z, yaw, l, w, h)."""
    return np.array([b[0], b[1] + b[5] / 2, b[2], b[6], b[3], b[4], b[5]])


def py_ab3dmot(frames, scores, max_age=2, min_hits=3, thr=0.01):
    """AB3DMOT v1 on filterpy + scipy; IoU from badet.pairwise_iou. Returns per frame the reported
    (detection of the last match, id, box, score, matched) rows."""
    tracks, next_id, out = [], 1, []
    for k, (dets, sc) in enumerate(zip(frames, scores), start=1):
        for t in tracks:
            t.predict()
        births = list(range(len(dets)))
        matched = {}
        if tracks and len(dets):
            pred = np.array([t.box() for t in tracks])
            iou = badet.pairwise_iou(dets, pred, metric="iou_3d")
            rows, cols = linear_sum_assignment(-iou)
            births = [d for d in range(len(dets)) if d not in set(rows)]
            for r, c in zip(rows, cols):
                if iou[r, c] >= thr:
                    matched[r] = c
                else:
                    births.append(r)
        for r, c in matched.items():
            tracks[c].update(measurement(dets[r]), sc[r], r)
        for d in births:
            tracks.append(PyTrack(measurement(dets[d]), next_id, sc[d], d))
            next_id += 1
        out.append([(t.det, t.id, t.box(), t.score, t.tsu == 0) for t in tracks
                    if t.tsu < max_age and (t.hits >= min_hits or k <= min_hits)])
        tracks = [t for t in tracks if t.tsu < max_age]
    return out


def evaluate_quality(data, names, results):
    """Writes each tracker's KITTI results and scores them with badet's KITTI evaluation."""
    labels = [str(data / "label_02" / f"{n}.txt") for n in names]
    if not all(Path(f).is_file() for f in labels):
        print("quality: ground-truth labels not found, skipped")
        return
    print("quality, all sequences, 3D IoU 0.25 (badet's KITTI evaluation):")
    with tempfile.TemporaryDirectory() as tmp:
        for name, per_seq in results.items():
            files = []
            for s, frames in enumerate(per_seq):
                rows = [(k, tid, b2, b3, sc) for k, frame_rows in enumerate(frames) for tid, b2, b3, sc in frame_rows]
                path = os.path.join(tmp, f"{len(files)}_{names[s]}.txt")
                tracking.write_kitti_tracking_results(
                    path, [r[0] for r in rows], [r[1] for r in rows], np.array([r[2] for r in rows]).reshape(-1, 4),
                    np.array([r[3] for r in rows]).reshape(-1, 7), np.array([r[4] for r in rows]))
                files.append(path)
            e = tracking.evaluate_kitti_mot(labels, files)
            b = e["best"]
            print(f"  {name:26s} sAMOTA {100 * e['samota']:6.2f}  MOTA {100 * b['mota']:6.2f}  HOTA {100 * b['hota']:6.2f}"
                  f"  FP {b['fp']:5d}  FN {b['fn']:5d}  IDS {b['id_switches']:3d}  FRAG {b['fragments']:3d}")


def with_2d_boxes(frames, box2d):
    """(det, id, box, score) rows to (id, 2D box, box, score): the 2D box of the track's last match."""
    last, out = {}, []
    for k, rows in enumerate(frames):
        frame_out = []
        for det, tid, box, score in rows:
            if det >= 0:
                last[tid] = box2d[k][det]
            frame_out.append((tid, last[tid], box, score))
        out.append(frame_out)
    return out


def run_badet(seqs, options):
    """Per frame update() and tracks() (the reported ids, boxes, scores, detections as arrays)."""
    outs = []
    for boxes, scores in seqs:
        tr = badet.Tracker(options)
        outs.append([(tr.update(b, sc), tr.tracks())[1] for b, sc in zip(boxes, scores)])
    return outs


def rows_of(frames):
    """badet's per-frame arrays as the (det, id, box, score) rows of the comparison (outside the timing)."""
    return [[(int(d), int(i), bx, float(s)) for d, i, bx, s in zip(t["detections"], t["ids"], t["boxes"], t["scores"])]
            for t in frames]


def run_python(seqs):
    outs = []
    for boxes, scores in seqs:
        frames = py_ab3dmot(boxes, scores)
        outs.append([[(d if m else -1, i, bx, sc) for d, i, bx, sc, m in rows] for rows in frames])
    return outs


def same_rows(a, b):
    """Frames whose reported (id, box) rows agree (boxes to 1e-6)."""
    same = total = 0
    for sa, sb in zip(a, b):
        for fa, fb in zip(sa, sb):
            total += 1
            ka = sorted((i, tuple(np.round(bx, 6))) for _, i, bx, _ in fa)
            kb = sorted((i, tuple(np.round(bx, 6))) for _, i, bx, _ in fb)
            same += ka == kb
    return same, total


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
        seqs.append(([np.ascontiguousarray(d["box3d"][d["frame"] == k]) for k in range(n)],
                     [np.ascontiguousarray(d["score"][d["frame"] == k]) for k in range(n)]))
        names.append(f.stem)
        box2d.append([np.ascontiguousarray(d["box2d"][d["frame"] == k]) for k in range(n)])
    frames = sum(len(s[0]) for s in seqs)

    timings, results = {}, {}
    for name, run in (("badet, preset ab3dmot", lambda: run_badet(seqs, {"preset": "ab3dmot"})),
                      ("badet, default", lambda: run_badet(seqs, {})),
                      ("filterpy + scipy, AB3DMOT v1", lambda: run_python(seqs))):
        t0 = time.perf_counter()
        results[name] = run()
        timings[name] = time.perf_counter() - t0
    for name in ("badet, preset ab3dmot", "badet, default"):
        results[name] = [rows_of(f) for f in results[name]]
    peer = timings["filterpy + scipy, AB3DMOT v1"]
    # The same trackers over whole sequences in one call each, on one thread (ids per frame only).
    batch = [[(b, sc) for b, sc in zip(boxes, scores)] for boxes, scores in seqs]
    for name, options in (("badet.batch, preset ab3dmot", {"preset": "ab3dmot"}), ("badet.batch, default", {})):
        t0 = time.perf_counter()
        badet.batch.track_sequences(batch, num_threads=1, options=options)
        timings[name] = time.perf_counter() - t0
    print(f"{frames} frames in {len(seqs)} sequences: per-frame Python loops with the reported rows, "
          "and badet.batch.track_sequences (one call per run, one thread, ids per frame)")
    for name, t in timings.items():
        print(f"  {name:30s} {frames / t:10.0f} frames/s  ({peer / t:.1f}x the filterpy peer)")
    same, total = same_rows(results["badet, preset ab3dmot"], results["filterpy + scipy, AB3DMOT v1"])
    print(f"frames with identical (id, box) rows, preset ab3dmot vs filterpy + scipy: {same}/{total}")

    evaluate_quality(args.data, names, {k: [with_2d_boxes(f, box2d[s]) for s, f in enumerate(v)]
                                        for k, v in results.items()})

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
