"""Learned RoI features: a small convolutional network trained with the featuremetric OBA loss.

The paper's second stage pools RoI features from the image and learns them with the featuremetric
OBA loss (Eq. 10-12) so that dense matching gives long, right keypoint tracks. This module is that
feature source for ``badet.Pipeline``; it needs PyTorch (``import torch``), which badet's other
modules do not.

- ``crop_rois(image, boxes2d, rows, cols)`` resamples each box (clipped to the image as the
  reference detector clips it, ``clip_roi_boxes``) to a fixed patch: ``SAMPLES_PER_CELL`` samples
  per RoI cell and ``MARGIN_CELLS`` cells of context on every side, read bilinearly from the level
  of a 2 x 2 box-filter pyramid whose pixels are at most one sample apart (so that a large box is
  averaged, not aliased), and standardised to zero mean and unit variance (free of the patch's
  contrast and brightness).
- ``RoiFeatureNet`` maps the patches to (M, C, rows, cols) features: two 3 x 3 convolutions at the
  sample rate, a 2 x 2 average pool (one output per cell, centred on the cell), two more 3 x 3
  convolutions and a 1 x 1 one; the margin is cut off.
- ``RoiFeatureExtractor(net)`` is clipping, cropping and the network as one module, the one
  ``export_extractor`` writes as TorchScript and ``load_extractor`` reads (Python) and
  ``badet::TorchRoiFeatures`` runs (C++); ``DEFAULT_WEIGHTS`` is the committed one, written by
  ``python/examples/train_roi_features.py``.
- ``FeaturemetricObaLoss`` is Eq. 12 for one frame pair as a ``torch.autograd.Function``, computed
  by badet (``badet.features.correspondence_loss``), the training loss.
- ``LearnedDetector(boxes, extractor)`` is a ``badet.Pipeline`` detector: the detections of
  ``boxes`` (as ``badet.pipeline.ReferenceDetector``) and the extractor's RoI features.

The network's input is the pipeline's grey image, so the same weights serve any first-stage
detector that gives 2D boxes.
"""

import pathlib
from typing import List, Tuple

import numpy as np

from ._core import features as _features
from .pipeline import ReferenceDetector

try:
    import torch
    from torch import nn
    import torch.nn.functional as F
except ImportError:  # torch is optional: this module's functions say so when called
    torch = None

ROWS, COLS = 12, 16
SAMPLES_PER_CELL = 2
MARGIN_CELLS = 2
DEFAULT_WEIGHTS = pathlib.Path(__file__).resolve().parent / "data" / "roi_features.torchscript.pt"


def _require_torch():
    if torch is None:
        raise ImportError("badet.learned needs PyTorch (pip install torch, or Debian's python3-torch)")


def clip_roi_boxes(boxes2d, width, height):
    """The boxes the features are pooled on: each box clipped to the width x height image, a box
    (nearly) outside it kept one pixel wide at the border (``badet::clip_roi_box``)."""
    _require_torch()
    b = np.array(boxes2d, dtype=np.float64).reshape(-1, 4)
    if not np.all(np.isfinite(b)):
        raise ValueError("boxes2d: expected finite (M, 4) boxes (x1, y1, x2, y2)")
    return _clip_boxes(torch.from_numpy(b), float(width), float(height)).numpy()


def _as_image_tensor(image):
    img = np.asarray(image)
    if img.ndim != 2 or img.shape[0] < 2 or img.shape[1] < 2:
        raise ValueError(f"image: expected an (H, W) grey image, got shape {img.shape}")
    if img.dtype not in (np.float32, np.float64):
        raise ValueError(f"image: expected dtype float32 or float64, got {img.dtype}")
    if not np.all(np.isfinite(img)):
        raise ValueError("image: has non-finite values")
    return torch.from_numpy(np.ascontiguousarray(img, dtype=np.float32))


def _mean_pool2(x: "torch.Tensor") -> "torch.Tensor":
    """2 x 2 means of an (N, C, H, W) tensor, odd last rows and columns dropped (avg_pool2d(x, 2)):
    four strided views added, several times faster than libtorch 1.13's avg_pool2d on one core."""
    h, w = x.shape[2] // 2 * 2, x.shape[3] // 2 * 2
    x = x[:, :, :h, :w]
    return (x[:, :, 0::2, 0::2] + x[:, :, 1::2, 0::2] + x[:, :, 0::2, 1::2] + x[:, :, 1::2, 1::2]) * 0.25


def _pyramid(image: "torch.Tensor") -> "List[torch.Tensor]":
    """Levels of 2 x 2 box filtering of an (H, W) image, as (1, 1, H_l, W_l) tensors: level l pixel
    (i, j) is the mean of level-0 pixels [2^l i, 2^l (i + 1)) x [2^l j, 2^l (j + 1)), so a level-0
    coordinate x is x / 2^l there. Levels stop at 4 pixels on the short side."""
    levels = [image[None, None]]
    while min(levels[-1].shape[2], levels[-1].shape[3]) >= 8:
        levels.append(_mean_pool2(levels[-1]))
    return levels


def _clip_boxes(boxes: "torch.Tensor", width: float, height: float) -> "torch.Tensor":
    """badet::clip_roi_box of every row of an (M, 4) float64 tensor."""
    x1 = boxes[:, 0].clamp(0.0, width)
    x2 = boxes[:, 2].clamp(0.0, width)
    y1 = boxes[:, 1].clamp(0.0, height)
    y2 = boxes[:, 3].clamp(0.0, height)
    narrow = x2 - x1 < 1
    x1 = torch.where(narrow, x1.clamp(max=width - 1), x1)
    x2 = torch.where(narrow, x1 + 1, x2)
    flat = y2 - y1 < 1
    y1 = torch.where(flat, y1.clamp(max=height - 1), y1)
    y2 = torch.where(flat, y1 + 1, y2)
    return torch.stack([x1, y1, x2, y2], dim=1)


def _crop(levels: "List[torch.Tensor]", boxes: "torch.Tensor", rows: int, cols: int, samples: int,
          margin: int) -> "torch.Tensor":
    """(M, 1, (rows + 2 margin) samples, (cols + 2 margin) samples) standardised patches of the
    (clipped, float64) boxes. One grid_sample per pyramid level in use, not per box: TorchScript
    runs each tensor operation through its interpreter."""
    ph, pw = (rows + 2 * margin) * samples, (cols + 2 * margin) * samples
    m = boxes.shape[0]
    out = torch.zeros((m, 1, ph, pw), dtype=torch.float32)
    cw = (boxes[:, 2] - boxes[:, 0]) / cols
    ch = (boxes[:, 3] - boxes[:, 1]) / rows
    # Each box's level: the finest whose pixels are at most one sample apart, floor(log2(step))
    # by exact halvings, capped at the coarsest level.
    step = torch.minimum(cw, ch) / samples
    level = torch.zeros(m, dtype=torch.int64)
    for _ in range(len(levels) - 1):
        up = (step >= 2.0) & (level + 1 < len(levels))
        step = torch.where(up, step / 2.0, step)
        level = level + up.to(torch.int64)
    scale = torch.pow(2.0, level.to(torch.float64))
    # Sample j sits at x1 - margin cw + (j + 0.5) cw / samples (level-0 pixel coordinates, pixel
    # centres at u + 0.5), divided by the level's scale; grid_sample's align_corners=False
    # normalises by the level's width.
    j = torch.arange(pw, dtype=torch.float64)
    i = torch.arange(ph, dtype=torch.float64)
    xs = ((boxes[:, 0] - margin * cw)[:, None] + (j + 0.5)[None, :] * (cw / samples)[:, None]) / scale[:, None]
    ys = ((boxes[:, 1] - margin * ch)[:, None] + (i + 0.5)[None, :] * (ch / samples)[:, None]) / scale[:, None]
    for l in range(len(levels)):
        idx = (level == l).nonzero().flatten()
        n = idx.shape[0]
        if n == 0:
            continue
        img = levels[l]
        gx = (2.0 * xs[idx] / img.shape[3] - 1.0).to(torch.float32)
        gy = (2.0 * ys[idx] / img.shape[2] - 1.0).to(torch.float32)
        grid = torch.stack([gx[:, None, :].expand(n, ph, pw), gy[:, :, None].expand(n, ph, pw)], dim=-1)
        sampled = F.grid_sample(img, grid.reshape(1, n * ph, pw, 2), mode="bilinear", padding_mode="border",
                                align_corners=False)
        out[idx] = sampled.reshape(n, 1, ph, pw)
    mean = out.mean(dim=(2, 3), keepdim=True)
    std = out.std(dim=(2, 3), keepdim=True)
    # A flat patch stays flat (the floor, in grey levels, keeps noise from being amplified).
    return (out - mean) / (std + 0.02)


def crop_rois(image, boxes2d, rows=ROWS, cols=COLS):
    """The network's input: (M, 1, (rows + 2 m) s, (cols + 2 m) s) standardised patches of the boxes
    (used as given: clip them first with ``clip_roi_boxes``), s = SAMPLES_PER_CELL samples per
    cell, m = MARGIN_CELLS cells of context."""
    _require_torch()
    boxes = torch.from_numpy(np.asarray(boxes2d, dtype=np.float64).reshape(-1, 4))
    return _crop(_pyramid(_as_image_tensor(image)), boxes, rows, cols, SAMPLES_PER_CELL, MARGIN_CELLS)


if torch is not None:

    class RoiFeatureNet(nn.Module):
        """Patches (M, 1, (rows + 2 m) s, (cols + 2 m) s) -> features (M, channels, rows, cols)."""

        def __init__(self, channels=32, width=24, fine=(8, 16)):
            super().__init__()
            self.channels, self.width = int(channels), int(width)
            self.fine_widths = [int(c) for c in fine]
            self.samples, self.margin = SAMPLES_PER_CELL, MARGIN_CELLS
            if self.samples != 2:
                raise ValueError("RoiFeatureNet pools 2 x 2: SAMPLES_PER_CELL must be 2")
            self.fine = nn.Sequential(
                nn.Conv2d(1, self.fine_widths[0], 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(self.fine_widths[0], self.fine_widths[1], 3, padding=1),
                nn.ReLU(),
            )
            # After the 2 x 2 pool, output (r, c) covers samples 2r, 2r + 1: centred on cell r - m.
            self.coarse = nn.Sequential(
                nn.Conv2d(self.fine_widths[1], width, 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(width, width, 3, padding=1),
                nn.ReLU(),
                # Dilation changes nothing for a 1 x 1 kernel; libtorch 1.13 sends an undilated one
                # on one thread to its slow (generic BLAS) convolution instead of oneDNN's.
                nn.Conv2d(width, channels, 1, dilation=2),
            )

        def forward(self, patches):
            f = self.coarse(_mean_pool2(self.fine(patches)))
            m = self.margin
            return f[:, :, m : f.shape[2] - m, m : f.shape[3] - m]


    class RoiFeatureExtractor(nn.Module):
        """The whole feature source as one module, the one TorchScript exports for C++:
        ``forward(image (H, W) float32, boxes2d (M, 4) float64) -> (features (M, C, rows, cols)
        float32, boxes clipped as badet::clip_roi_box)`` on the grid it was trained for, and
        ``features_on_grid(image, boxes2d, rows, cols)`` the same on another grid (the network is
        convolutional: a grid of other cell sizes resamples the box at 2 samples per cell, so the
        features stand for cells of that size). Inputs are not checked here; the Python and C++
        callers check them."""

        def __init__(self, net, rows=ROWS, cols=COLS):
            super().__init__()
            self.net = net
            self.rows, self.cols, self.channels = int(rows), int(cols), int(net.channels)
            self.samples, self.margin = int(net.samples), int(net.margin)

        def forward(self, image: torch.Tensor, boxes2d: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
            return self.features_on_grid(image, boxes2d, self.rows, self.cols)

        @torch.jit.export
        def features_on_grid(self, image: torch.Tensor, boxes2d: torch.Tensor, rows: int,
                             cols: int) -> Tuple[torch.Tensor, torch.Tensor]:
            boxes = _clip_boxes(boxes2d, float(image.shape[1]), float(image.shape[0]))
            patches = _crop(_pyramid(image), boxes, rows, cols, self.samples, self.margin)
            return self.net(patches), boxes


    class FeaturemetricObaLoss(torch.autograd.Function):
        """The featuremetric OBA loss of one frame pair (paper Eq. 12) for autograd:
        ``apply(logits (N, M), target (N,) int64) -> -sum_i log softmax(logits[i, :])[target[i]]``
        over the rows with a target (``target[i] >= 0``). badet computes the loss and dL/dC in C++
        (``badet.features.correspondence_loss``); backward hands that gradient on."""

        @staticmethod
        def forward(ctx, logits, target):
            C = logits.detach().to("cpu", torch.float64).numpy()
            loss, grad, _ = _features.correspondence_loss(C, target.detach().cpu().numpy().astype(np.int64))
            ctx.save_for_backward(torch.from_numpy(grad).to(logits.device, logits.dtype))
            return logits.new_tensor(loss)

        @staticmethod
        def backward(ctx, grad_output):
            (grad,) = ctx.saved_tensors
            return grad_output * grad, None


def export_extractor(net, path, rows=ROWS, cols=COLS):
    """Writes ``RoiFeatureExtractor(net)`` as TorchScript to ``path``: what ``load_extractor`` and
    the C++ ``badet::TorchRoiFeatures`` read."""
    _require_torch()
    torch.jit.script(RoiFeatureExtractor(net.eval(), rows, cols)).save(str(path))


def load_extractor(path=None):
    """The TorchScript feature extractor at ``path`` (default ``DEFAULT_WEIGHTS``). Raises
    ValueError when the file is missing or is not such a module."""
    _require_torch()
    path = pathlib.Path(path) if path is not None else DEFAULT_WEIGHTS
    try:
        module = torch.jit.load(str(path), map_location="cpu")
        sizes = (int(module.rows), int(module.cols), int(module.channels))
    except Exception as e:  # any failure to read is the file's fault: say which file
        raise ValueError(f"load_extractor: cannot load a RoI feature extractor from {path}: {e}") from e
    if min(sizes) < 1:
        raise ValueError(f"load_extractor: {path} has rows, cols, channels {sizes}")
    return module.eval()


def roi_features(extractor, image, boxes2d, grid=None):
    """The features of every box of a frame in the detector interface's shapes: ``{"features":
    (M, C, rows, cols) float32, "boxes2d": (M, 4) the clipped boxes they were pooled on}``.
    ``extractor``: a ``RoiFeatureExtractor`` or the module ``load_extractor`` gives. ``grid``:
    ``(rows, cols)`` of every box's RoI grid (default: the extractor's ``rows`` and ``cols``)."""
    _require_torch()
    rows, cols = (int(extractor.rows), int(extractor.cols)) if grid is None else _grid_size(grid)
    img = _as_image_tensor(image)
    boxes = np.asarray(boxes2d, dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f"boxes2d: expected shape (M, 4), got {boxes.shape}")
    if not np.all(np.isfinite(boxes)):
        raise ValueError("boxes2d: has non-finite values")
    if len(boxes) == 0:
        return {"features": np.zeros((0, extractor.channels, rows, cols), np.float32), "boxes2d": boxes.copy()}
    boxes_t = torch.from_numpy(np.ascontiguousarray(boxes))
    with torch.no_grad():
        if grid is None:
            f, clipped = extractor(img, boxes_t)
        elif hasattr(extractor, "features_on_grid"):
            f, clipped = extractor.features_on_grid(img, boxes_t, rows, cols)
        else:
            raise ValueError("roi_features: this extractor has no features_on_grid (export it again to use a grid)")
    return {"features": f.numpy(), "boxes2d": clipped.numpy()}


def _grid_size(grid):
    """``grid`` as (rows, cols) of positive integers, or ValueError."""
    try:
        rows, cols = grid
    except (TypeError, ValueError):
        raise ValueError(f"grid: expected (rows, cols), got {grid!r}") from None
    if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1 for v in (rows, cols)):
        raise ValueError(f"grid: rows and cols must be positive integers, got {grid!r}")
    return int(rows), int(cols)


class LearnedDetector(ReferenceDetector):
    """A detector for ``badet.Pipeline``: the detections of ``boxes`` (a callable with ``detect``'s
    signature or a sequence of ``detect`` dicts, as ``ReferenceDetector``) and RoI features from
    the trained network. ``extractor``: a TorchScript file (default ``DEFAULT_WEIGHTS``) or a
    loaded extractor. ``threads``: torch's intra-op threads while computing features."""

    def __init__(self, boxes, extractor=None, *, threads=1):
        _require_torch()
        module = extractor if isinstance(extractor, torch.nn.Module) else load_extractor(extractor)
        super().__init__(boxes, int(module.rows), int(module.cols))
        self.extractor = module
        self.threads = int(threads)
        if self.threads < 1:
            raise ValueError("threads must be >= 1")

    def roi_features(self, index, image, boxes2d):
        if image is None:
            raise ValueError("LearnedDetector.roi_features: needs the frame's image (push(image))")
        previous = torch.get_num_threads()
        torch.set_num_threads(self.threads)
        try:
            return roi_features(self.extractor, image, boxes2d)
        finally:
            torch.set_num_threads(previous)


__all__ = [
    "COLS",
    "DEFAULT_WEIGHTS",
    "LearnedDetector",
    "ROWS",
    "clip_roi_boxes",
    "crop_rois",
    "export_extractor",
    "load_extractor",
    "roi_features",
]
if torch is not None:
    __all__ += ["FeaturemetricObaLoss", "RoiFeatureExtractor", "RoiFeatureNet"]
