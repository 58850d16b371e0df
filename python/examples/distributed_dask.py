"""Spreading simulated sequences over a Dask cluster, for data that outgrow one machine.

Each Dask task runs ``badet.batch.run_sim_pipelines`` on a chunk of seeds (the whole BA-Det
pipeline on one simulated sequence per seed, on ``--threads`` C++ threads inside the worker, GIL
released) and sends back only what the evaluation needs: every stage's boxes and scores per frame
and the ground truth. The client then pools all frames of all sequences into one
``badet.evaluation.ApEvaluator`` per stage, in seed order, so the table is the same as one
machine's run over the same seeds (AP over many sequences is not the mean of per-sequence APs,
which is why the boxes travel rather than the per-sequence APs)::

    pip install "dask[distributed]"
    python distributed_dask.py --seeds 0-19 --frames 150 --workers 4          # a LocalCluster
    python distributed_dask.py --seeds 0-999 --scheduler tcp://host:8786     # an existing cluster

On a real cluster every worker needs badet installed (``pip install .`` from a clone). A Python
detector (``badet.Pipeline(detector, camera)``) distributes the same way: make ``run_chunk`` build
the detector and loop over its sequences; processes sidestep the GIL that threads would share.
"""

import argparse
import json
import sys
import time

import badet

try:
    from dask.distributed import Client, LocalCluster
except ImportError:  # dask is optional: pip install "dask[distributed]"
    Client = LocalCluster = None


def run_chunk(seeds, frames, threads):
    """One task: the pipeline on `seeds`; returns per seed the stage boxes and the ground truth."""
    runs = badet.batch.run_sim_pipelines(
        seeds, num_threads=threads, sequence_options={"num_frames": frames}, evaluate=False
    )
    keep = ("boxes", "scores")
    return [
        {
            "seed": r["seed"],
            "stage_names": r["stage_names"],
            "stages": [[{k: f[k] for k in keep} for f in stage] for stage in r["stages"]],
            "ground_truth": [{"boxes": g["boxes"], "ignore": g["ignore"]} for g in r["ground_truth"]],
            "stats": r["stats"],
        }
        for r in runs
    ]


def pooled_ap(runs, num_stages):
    """One ApEvaluator per stage over every frame of every run, in the order given."""
    evaluators = [badet.evaluation.ApEvaluator() for _ in range(num_stages)]
    for run in runs:
        for s, stage in enumerate(run["stages"]):
            for out, gt in zip(stage, run["ground_truth"]):
                evaluators[s].add_frame(out["boxes"], out["scores"], gt["boxes"], gt["ignore"])
    return [e.result() for e in evaluators]


def parse_seeds(text):
    first, _, last = text.partition("-")
    first, last = int(first), int(last or first)
    if first > last:
        raise argparse.ArgumentTypeError("--seeds must be A-B with A <= B")
    return list(range(first, last + 1))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-7"), help="seed range A-B (inclusive)")
    parser.add_argument("--frames", type=int, default=40, help="frames per sequence")
    parser.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    parser.add_argument("--threads", type=int, default=1, help="C++ threads per task (badet.batch)")
    parser.add_argument("--chunk", type=int, default=1, help="seeds per task")
    parser.add_argument("--scheduler", help="address of an existing Dask scheduler (default: a LocalCluster)")
    parser.add_argument("--json", help="write the per-stage results to this file")
    args = parser.parse_args(argv)
    if Client is None:
        print('dask.distributed is not installed: pip install "dask[distributed]"', file=sys.stderr)
        return 2

    chunks = [args.seeds[i : i + args.chunk] for i in range(0, len(args.seeds), args.chunk)]
    t0 = time.perf_counter()
    if args.scheduler:
        client = Client(args.scheduler)
        cluster = None
    else:
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        futures = client.map(run_chunk, chunks, frames=args.frames, threads=args.threads, pure=False)
        runs = [run for chunk in client.gather(futures) for run in chunk]  # seed order
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    wall = time.perf_counter() - t0

    if not runs:
        print("no seeds", file=sys.stderr)
        return 2
    stage_names = runs[0]["stage_names"]
    results = pooled_ap(runs, len(stage_names))
    frames = sum(r["stats"]["frames"] for r in runs)
    print(f"{len(runs)} sequences, {frames} frames, {len(chunks)} tasks on {args.scheduler or f'{args.workers} local workers'}: {wall:.1f} s")
    print(f"{'stage':<17} {'AP70':>6} {'APH70':>6} {'AP50':>6}")
    for name, r in zip(stage_names, results):
        o = r["overall"]
        print(f"{name:<17} {100 * o['ap'][0]:6.2f} {100 * o['aph'][0]:6.2f} {100 * o['ap'][1]:6.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"seeds": args.seeds, "frames": args.frames, "stage_names": stage_names, "ap": results}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
