"""Many sequences at once on a pool of C++ threads (see docs/python.md).

``run_sim_pipelines(seeds, num_threads=0, ...)`` runs the whole BA-Det pipeline (simulated video,
the C++ SimulatedMonocularDetector and reference RoI features, tracking, matching, OBA, rescoring,
interpolation) and its per-stage 3D AP evaluation on one simulated sequence per seed.
``track_sequences(sequences, num_threads=0, **tracker_options)`` runs one ``badet.Tracker`` per
sequence of (N, 7) box arrays. Both release the GIL, run each sequence independently and
deterministically (the results do not depend on ``num_threads``) and run no Python code on their
threads. Python detectors need the GIL, so threads would serialise on it: run ``badet.Pipeline``
per sequence in processes instead (``python/examples/distributed_dask.py``).
"""

from ._core import batch as _batch

run_sim_pipelines = _batch.run_sim_pipelines
track_sequences = _batch.track_sequences

__all__ = ["run_sim_pipelines", "track_sequences"]
