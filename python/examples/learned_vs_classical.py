"""badet_demo's tables from Python: the BA-Det pipeline on the simulated benchmark with learned
RoI features (badet.learned, the committed network) beside the classical dense descriptor, on the
same seeds, detections and ground truth, in one run.

The classical run is badet.batch.run_sim_pipelines (the C++ reference detector, which
badet.pipeline.ReferenceDetector equals to 1e-9); the learned run pushes the same rendered frames
through badet.Pipeline with badet.learned.LearnedDetector. Both are scored by one evaluator per
stage over all seeds (3D AP at IoU 0.7 and 0.5 by distance band, as badet_demo).

    python learned_vs_classical.py --seeds 0-19 [--json out.json] [--log run.log]
"""

import argparse
import json
import sys
import time

import torch

import badet
from badet import learned
from train_roi_features import make_log  # this folder's training script

class Timed(learned.LearnedDetector):
    """LearnedDetector that adds the time of its roi_features (the network alone) to ``seconds``."""

    seconds = 0.0

    def roi_features(self, index, image, boxes2d):
        t = time.perf_counter()
        out = super().roi_features(index, image, boxes2d)
        Timed.seconds += time.perf_counter() - t
        return out


def run_learned(seed, frames, extractor, options, chunk=25):
    dets = badet.sim.pipeline_detections(seed, num_frames=frames)
    first = badet.sim.generate_sequence(seed, frames=[0])
    K = first["camera"]["K"]
    p = badet.Pipeline(Timed(dets, extractor), camera=(K[0][0], K[1][1], K[0][2], K[1][2]), online=False,
                       **options)
    for start in range(0, frames, chunk):  # rendered in chunks: a sequence's images would be ~0.5 GB
        seq = badet.sim.generate_sequence(seed, frames=list(range(start, min(start + chunk, frames))))
        for image, T in zip(seq["images"], seq["T_world_cam"]):
            p.push(image, T)
    return p.finish()


def ap_table(evaluators):
    rows = []
    for name, ev in evaluators:
        r = ev.result()
        bands = " ".join(f"{100 * b['ap'][0]:6.2f}" for b in r["bands"])
        rows.append((name, 100 * r["overall"]["ap"][0], 100 * r["overall"]["ap"][1], bands))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0-19", help="seed range A-B (inclusive)")
    ap.add_argument("--frames", type=int, default=150, help="frames per sequence")
    ap.add_argument("--weights", default=None, help="TorchScript feature extractor (default: badet.learned.DEFAULT_WEIGHTS)")
    ap.add_argument("--k", type=int, default=None,
                    help="pipeline option k for both runs: the most similar matches kept per frame pair (0: all)")
    ap.add_argument("--json", default=None, help="write the figures as JSON here")
    ap.add_argument("--log", default=None, help="log file, one line per sequence")
    a = ap.parse_args(argv)
    lo, hi = (int(x) for x in (a.seeds.split("-") + a.seeds.split("-"))[:2]) if "-" in a.seeds else (int(a.seeds),) * 2
    seeds = list(range(lo, hi + 1))
    torch.set_num_threads(1)
    extractor = learned.load_extractor(a.weights)
    log = make_log(a.log)
    kinds = ("classical", "learned")
    evaluators = {k: None for k in kinds}
    totals = {k: {"keypoint_tracks": 0, "length_sum": 0.0, "features_s": 0.0, "frames": 0, "matching_s": 0.0,
                  "oba_s": 0.0, "refined_tracklets": 0} for k in kinds}
    stage_names = None
    options = {} if a.k is None else {"k": a.k}
    for n, seed in enumerate(seeds):
        cpp = badet.batch.run_sim_pipelines([seed], num_threads=1, sequence_options={"num_frames": a.frames},
                                            pipeline_options=options, evaluate=False)[0]
        Timed.seconds = 0.0
        py = run_learned(seed, a.frames, extractor, options)
        if stage_names is None:
            stage_names = cpp["stage_names"]
            for k in kinds:
                evaluators[k] = [badet.evaluation.ApEvaluator() for _ in stage_names]
        for k, res in (("classical", cpp), ("learned", py)):
            for s, ev in enumerate(evaluators[k]):
                for f, gt in enumerate(cpp["ground_truth"]):
                    b = res["stages"][s][f]
                    ev.add_frame(b["boxes"], b["scores"], gt["boxes"], gt["ignore"])
            st, tot = res["stats"], totals[k]
            tot["keypoint_tracks"] += st["keypoint_tracks"]
            tot["length_sum"] += st["mean_keypoint_track_length"] * st["keypoint_tracks"]
            tot["frames"] += st["frames"]
            tot["matching_s"] += st["matching_s"] + st["tracks_s"]
            tot["oba_s"] += st["oba_s"]
            tot["refined_tracklets"] += st["refined_tracklets"]
        totals["classical"]["features_s"] += cpp["stats"]["features_s"]
        totals["learned"]["features_s"] += Timed.seconds
        log(f"seed {seed} ({n + 1}/{len(seeds)}): keypoint tracks classical {cpp['stats']['keypoint_tracks']} "
            f"(mean {cpp['stats']['mean_keypoint_track_length']:.2f} frames), learned {py['stats']['keypoint_tracks']} "
            f"(mean {py['stats']['mean_keypoint_track_length']:.2f})")

    out = {"seeds": [lo, hi], "frames": a.frames, "stage_names": stage_names}
    print(f"\nseeds {lo}-{hi}, {a.frames} frames each; 3D AP70 (AP50) overall and AP70 by distance band "
          f"[0, 30) [30, 50) [50, inf) m")
    for k in kinds:
        tot = totals[k]
        length = tot["length_sum"] / max(tot["keypoint_tracks"], 1)
        per = lambda s: 1e3 * s / max(tot["frames"], 1)
        print(f"\n{k} features: keypoint tracks {tot['keypoint_tracks']}, mean keypoint-track length {length:.2f} frames; "
              f"ms per frame: RoI features {per(tot['features_s']):.2f}, matching + tracks {per(tot['matching_s']):.2f}, "
              f"OBA {per(tot['oba_s']):.2f}; refined tracklets {tot['refined_tracklets']}")
        rows = ap_table(list(zip(stage_names, evaluators[k])))
        for name, ap70, ap50, bands in rows:
            print(f"  {name:<22} {ap70:6.2f} ({ap50:6.2f})   {bands}")
        out[k] = {"keypoint_tracks": tot["keypoint_tracks"], "mean_keypoint_track_length": length,
                  "features_ms_per_frame": per(tot["features_s"]), "matching_ms_per_frame": per(tot["matching_s"]),
                  "oba_ms_per_frame": per(tot["oba_s"]), "refined_tracklets": tot["refined_tracklets"],
                  "stages": {name: ev.result() for name, ev in zip(stage_names, evaluators[k])}}
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
