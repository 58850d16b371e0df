"""Trains badet.learned's RoI feature network with the featuremetric OBA loss (paper Eq. 10-12).

Data: simulated video (badet.sim) on training seeds only (the fixed benchmark's seeds 0-39 and the
validation seeds are not among them). For every detection of an anchor frame that is the same
object as a detection a few frames later, the ground-truth correspondences of its RoI cells come
from ``badet.features.ground_truth_correspondences``: a cell's centre is lifted with the rendered
depth (Eq. 10's inverse projection), moved by the two ground-truth object poses and projected into
the later box. A cell counts only when its depth lies on the object (the lifted point inside the
object's box) and the cell it lands in sees the same surface point (its own lifted point within a
cell's size in metres), so background, occluders and points hidden in the later frame give no
target. Both orders of every pair are used.

Loss: for a pair, logits C = f_t f_t'^T / temperature of the unit feature rows (Eq. 5 and 11) and
``badet.learned.FeaturemetricObaLoss`` (Eq. 12, computed by badet, its gradient handed to autograd), averaged over
the cells with a target. Adam with cosine decay (the paper's optimiser), fixed seeds, CPU.

    python train_roi_features.py --out extractor.pt --curve loss.svg   # the committed extractor
    python train_roi_features.py --mini                                # CI: short run, loss must fall

Progress goes to the terminal, one line per step of the log (``--log``).
"""

import argparse
import math
import pathlib
import sys
import time

import numpy as np
import torch

import badet
from badet import learned

TEMPERATURE = 0.1  # the matcher's (MatchOptions::temperature)


def pose_matrix(box):
    """T_cam_obj of a (x, y, z, l, w, h, yaw) box: R_y(yaw), the centre (docs/conventions.md)."""
    c, s = math.cos(box[6]), math.sin(box[6])
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    T[:3, 3] = box[:3]
    return T


def lift_cells(box2d, depth, K, T_cam_obj, rows, cols):
    """Cell centres' depths and their points in the object frame (NaN where the rendered depth is
    not finite: sky)."""
    centers = badet.features.cell_centers(box2d, rows, cols)
    u = np.clip(centers[:, 0].astype(int), 0, depth.shape[1] - 1)
    v = np.clip(centers[:, 1].astype(int), 0, depth.shape[0] - 1)
    z = depth[v, u].astype(np.float64)
    z = np.where(np.isfinite(z), z, np.nan)
    rays = np.linalg.solve(K, np.vstack([centers.T, np.ones(len(centers))]))
    with np.errstate(invalid="ignore"):
        p_obj = T_cam_obj[:3, :3].T @ (rays * z - T_cam_obj[:3, 3:4])
    return z, p_obj.T


def on_object(p_obj, box, margin=0.05):
    half = np.array([box[3], box[5], box[4]]) / 2 * (1 + margin)  # l along x, h along y, w along z
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(p_obj) <= half, axis=1)


def lifted_entry(patch, box2d, box3d, depth, K, rows, cols):
    """What a pair's targets need of one detection, computed once however many pairs it is in: its
    patch index, 2D box, pose T_cam_obj, the cells' depths (NaN off the object) and points in the
    object frame, and which of those points lie on the object's box."""
    T = pose_matrix(box3d)
    z, p_obj = lift_cells(box2d, depth, K, T, rows, cols)
    on = on_object(p_obj, box3d)
    return {"patch": patch, "box2d": box2d, "T": T, "z": z, "p_obj": p_obj, "on": on,
            "depth_on": np.where(on, z, np.nan)}


def pair_target(a, b, K, rows, cols):
    """Ground-truth cell of box b for every cell of box a (-1: none); a, b: lifted_entry dicts."""
    target = badet.features.ground_truth_correspondences(
        a["box2d"], rows, cols, b["box2d"], rows, cols, K, a["T"], b["T"], a["depth_on"])
    ok = target >= 0
    j = np.where(ok, target, 0)
    cell_m = b["z"][j] * max((b["box2d"][2] - b["box2d"][0]) / cols, (b["box2d"][3] - b["box2d"][1]) / rows) / K[0, 0]
    with np.errstate(invalid="ignore"):
        same = b["on"][j] & (np.linalg.norm(b["p_obj"][j] - a["p_obj"], axis=1) <= cell_m)
    return np.where(ok & same, target, -1)


def build_set(seeds, anchors, gaps, rows, cols, min_targets, log, describe=None):
    """Patches (N, 1, h, w) and pairs [(i, j, target (rows*cols,))] of the seeds; with
    ``describe(image, boxes) -> (M, C, rows, cols)``, also those features of every patch's box."""
    patches, pairs, described = [], [], []
    for n, seed in enumerate(seeds):
        dets = badet.sim.simulate_detections(seed)
        num_frames = len(dets)
        starts = np.linspace(0, num_frames - 1 - max(gaps), anchors).astype(int)
        frames = sorted({int(f) for s in starts for f in [s] + [s + g for g in gaps]})
        seq = badet.sim.generate_sequence(seed, frames=frames)
        K = seq["camera"]["K"]
        H, W = seq["images"].shape[1:]
        entries = {}  # (frame, gt id) -> patch index and what a target needs
        for k, f in enumerate(frames):
            objs = seq["objects"][k]
            box_of = {int(i): objs["box_cam"][q] for q, i in enumerate(objs["id"])}
            d = dets[f]
            keep = [q for q, g in enumerate(d["gt_id"]) if int(g) in box_of]
            if not keep:
                continue
            boxes = learned.clip_roi_boxes(d["box2d"][keep], W, H)
            crops = learned.crop_rois(seq["images"][k], boxes, rows, cols)
            if describe is not None:
                described.extend(torch.from_numpy(np.asarray(describe(seq["images"][k], boxes))))
            for q, box, crop in zip(keep, boxes, crops):
                g = int(d["gt_id"][q])
                entries[(f, g)] = lifted_entry(len(patches), box, box_of[g], seq["depth"][k], K, rows, cols)
                patches.append(crop)
        for s in starts:
            for g in gaps:
                for (f, gid), a in entries.items():
                    b = entries.get((int(s) + g, gid))
                    if f != s or b is None:
                        continue
                    for x, y in ((a, b), (b, a)):
                        t = pair_target(x, y, K, rows, cols)
                        if np.count_nonzero(t >= 0) >= min_targets:
                            pairs.append((x["patch"], y["patch"], torch.from_numpy(t.astype(np.int64))))
        log(f"data: seed {seed} ({n + 1}/{len(seeds)}): {len(patches)} patches, {len(pairs)} pairs so far")
    patches = torch.stack(patches) if patches else torch.zeros((0, 1, 1, 1))
    if describe is not None:
        return patches, pairs, torch.stack(described) if described else torch.zeros((0, 1, rows, cols))
    return patches, pairs


def pair_losses(net, patches, pairs):
    """Mean Eq. 12 loss per target cell over the pairs, and the share of cells whose best match is
    their target."""
    idx = sorted({p[0] for p in pairs} | {p[1] for p in pairs})
    return pair_scores(net(patches[idx]), {k: n for n, k in enumerate(idx)}, pairs)


def pair_scores(features, where, pairs):
    """pair_losses on features (n, C, rows, cols) of the patches, patch k at row where[k]."""
    f = torch.nn.functional.normalize(features.flatten(2), dim=1).transpose(1, 2)  # (n, cells, C) unit rows
    total, cells, right = 0.0, 0, 0
    for i, j, t in pairs:
        logits = f[where[i]] @ f[where[j]].T / TEMPERATURE
        total = total + learned.FeaturemetricObaLoss.apply(logits, t)
        valid = t >= 0
        cells += int(valid.sum())
        right += int((logits.argmax(dim=1)[valid] == t[valid]).sum())
    return total / max(cells, 1), right / max(cells, 1)


def evaluate(net, patches, pairs, batch):
    net.eval()
    with torch.no_grad():
        losses, accs, weights = [], [], []
        for k in range(0, len(pairs), batch):
            chunk = pairs[k : k + batch]
            loss, acc = pair_losses(net, patches, chunk)
            n = sum(int((t >= 0).sum()) for _, _, t in chunk)
            losses.append(float(loss) * n)
            accs.append(acc * n)
            weights.append(n)
    net.train()
    return sum(losses) / sum(weights), sum(accs) / sum(weights)


def write_curve(path, train, val, steps_per_eval):
    """A loss-curve picture (SVG): training loss per step, validation loss per evaluation."""
    w, h, pad = 640, 360, 50
    values = [v for v in train + [v for _, v in val] if math.isfinite(v)]
    lo, hi = min(values), max(values)
    n = max(len(train) - 1, 1)
    sx = lambda k: pad + (w - 2 * pad) * k / n
    sy = lambda v: h - pad - (h - 2 * pad) * (v - lo) / max(hi - lo, 1e-12)
    poly = lambda pts: " ".join(f"{sx(k):.1f},{sy(v):.1f}" for k, v in pts)
    lines = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
        f'<rect width="{w}" height="{h}" fill="white"/>',
        f'<line x1="{pad}" y1="{h - pad}" x2="{w - pad}" y2="{h - pad}" stroke="black"/>',
        f'<line x1="{pad}" y1="{pad}" x2="{pad}" y2="{h - pad}" stroke="black"/>',
        f'<text x="{w / 2}" y="{h - 15}" text-anchor="middle">step ({len(train)} steps)</text>',
        f'<text x="{pad - 5}" y="{pad}" text-anchor="end">{hi:.2f}</text>',
        f'<text x="{pad - 5}" y="{h - pad}" text-anchor="end">{lo:.2f}</text>',
        f'<text x="15" y="{h / 2}" transform="rotate(-90 15 {h / 2})" text-anchor="middle">loss per target cell (Eq. 12)</text>',
        f'<polyline fill="none" stroke="#1f77b4" stroke-width="1" points="{poly(list(enumerate(train)))}"/>',
        f'<polyline fill="none" stroke="#d62728" stroke-width="2" points="{poly(val)}"/>',
        f'<text x="{w - pad}" y="{pad}" text-anchor="end" fill="#1f77b4">training batches</text>',
        f'<text x="{w - pad}" y="{pad + 16}" text-anchor="end" fill="#d62728">validation seeds</text>',
        "</svg>",
    ]
    pathlib.Path(path).write_text("\n".join(lines) + "\n")


def make_log(path=None):
    """A progress logger: each message with the seconds since the start, on the terminal and, with
    ``path``, as one line of that log file."""
    log_file = open(path, "w") if path else None
    t0 = time.time()

    def log(msg):
        line = f"[{time.time() - t0:7.1f} s] {msg}"
        print(line, flush=True)
        if log_file:
            log_file.write(line + "\n")
            log_file.flush()

    return log


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train-seeds", default="1000-1063", help="training seeds A-B")
    ap.add_argument("--val-seeds", default="2000-2003", help="validation seeds A-B")
    ap.add_argument("--anchors", type=int, default=10, help="anchor frames per sequence")
    ap.add_argument("--gaps", default="1,2,3,5,8", help="frame gaps of the pairs")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch", type=int, default=32, help="pairs per step")
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--channels", type=int, default=32)
    ap.add_argument("--width", type=int, default=24, help="channels of the coarse convolutions")
    ap.add_argument("--fine", default="8,16", help="channels of the two fine convolutions")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="torch's seed (initial weights, batches)")
    ap.add_argument("--out", default=None, help="write the trained feature extractor here (TorchScript)")
    ap.add_argument("--curve", default=None, help="loss-curve SVG")
    ap.add_argument("--log", default=None, help="log file, one line per step")
    ap.add_argument("--mini", action="store_true",
                    help="CI: 2 training seeds, 60 steps; exit 1 unless the validation loss falls by 25 %%")
    a = ap.parse_args(argv)
    if a.mini:
        a.train_seeds, a.val_seeds, a.anchors, a.steps, a.gaps = "1000-1001", "2000-2000", 4, 60, "1,3"
    span = lambda s: list(range(int(s.split("-")[0]), int(s.split("-")[-1]) + 1))
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(a.seed)
    log = make_log(a.log)
    gaps = [int(g) for g in a.gaps.split(",")]
    rows, cols = learned.ROWS, learned.COLS
    train_patches, train_pairs = build_set(span(a.train_seeds), a.anchors, gaps, rows, cols, 10, log)
    val_patches, val_pairs = build_set(span(a.val_seeds), a.anchors, gaps, rows, cols, 10, log)
    if not train_pairs or not val_pairs:
        log("no pairs: nothing to train on")
        return 1
    net = learned.RoiFeatureNet(channels=a.channels, width=a.width, fine=[int(c) for c in a.fine.split(",")])
    opt = torch.optim.Adam(net.parameters(), lr=a.lr, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=a.lr, total_steps=a.steps, pct_start=0.1)
    eval_every = max(a.steps // 10, 1)
    v0, acc0 = evaluate(net, val_patches, val_pairs, 64)
    log(f"start: validation loss {v0:.4f}, top-1 {acc0:.3f} ({len(val_pairs)} pairs)")
    train_curve, val_curve = [], [(0, v0)]
    for step in range(1, a.steps + 1):
        chunk = [train_pairs[k] for k in rng.choice(len(train_pairs), size=min(a.batch, len(train_pairs)), replace=False)]
        loss, acc = pair_losses(net, train_patches, chunk)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        train_curve.append(float(loss))
        msg = f"step {step}/{a.steps}: loss {float(loss):.4f}, top-1 {acc:.3f}"
        if step % eval_every == 0 or step == a.steps:
            v, vacc = evaluate(net, val_patches, val_pairs, 64)
            val_curve.append((step - 1, v))
            msg += f"; validation loss {v:.4f}, top-1 {vacc:.3f}"
        log(msg)
    v1 = val_curve[-1][1]
    log(f"done: validation loss {v0:.4f} -> {v1:.4f} ({100 * (1 - v1 / v0):.1f} % lower)")
    if a.out:
        learned.export_extractor(net, a.out)
        log(f"feature extractor (TorchScript): {a.out}")
    if a.curve:
        write_curve(a.curve, train_curve, val_curve, eval_every)
        log(f"loss curve: {a.curve}")
    if a.mini and not v1 <= 0.75 * v0:
        log("mini run: the validation loss fell by less than 25 %")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
