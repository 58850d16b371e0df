from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
TrackFrame = Union[Dict[str, ArrayLike], Tuple[ArrayLike, ArrayLike], Tuple[ArrayLike, ArrayLike, ArrayLike]]

def run_sim_pipelines(
    seeds: Sequence[int],
    num_threads: int = 0,
    *,
    sequence_options: Optional[Dict[str, Any]] = None,
    detector_seed: int = 0,
    detector_options: Optional[Dict[str, float]] = None,
    reference_options: Optional[Dict[str, int]] = None,
    pipeline_options: Optional[Dict[str, Any]] = None,
    ground_truth: Optional[Dict[str, float]] = None,
    evaluate: bool = True,
) -> List[Dict[str, Any]]: ...
def track_sequences(
    sequences: Sequence[Sequence[TrackFrame]],
    num_threads: int = 0,
    options: Optional[Dict[str, Any]] = None,
    **kwargs: Any,
) -> List[List[npt.NDArray[np.int64]]]: ...

__all__: List[str]
