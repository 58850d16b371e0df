from typing import Any, Dict, List, Optional, Sequence, Tuple

CLASS_NAMES: Tuple[str, ...]

def generate_sequence(
    seed: int,
    frames: Optional[Sequence[int]] = None,
    options: Optional[Dict[str, Any]] = None,
    **kwargs: Any,
) -> Dict[str, Any]: ...
def simulate_detections(
    seed: int,
    frames: Optional[Sequence[int]] = None,
    detector_seed: int = 0,
    detector_options: Optional[Dict[str, float]] = None,
    options: Optional[Dict[str, Any]] = None,
    **kwargs: Any,
) -> List[Dict[str, Any]]: ...
def pipeline_detections(
    seed: int,
    frames: Optional[Sequence[int]] = None,
    detector_seed: int = 0,
    detector_options: Optional[Dict[str, float]] = None,
    options: Optional[Dict[str, Any]] = None,
    **kwargs: Any,
) -> List[Dict[str, Any]]: ...
