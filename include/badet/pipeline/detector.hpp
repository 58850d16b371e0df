// The network interface: what the pipeline needs from a first-stage detector, written down as a
// concept (compile-time; no virtual calls). A trained network, the reference detector
// (pipeline/reference_detector.hpp) and a Python callable (badet.Pipeline) all bind it.
#pragma once

#include <concepts>
#include <optional>
#include <span>
#include <vector>

#include "badet/common/image.hpp"
#include "badet/features/roi.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/detection.hpp"

namespace badet {

/// What the pipeline tells the detector about a frame.
struct PipelineFrame {
  int index{0};                            ///< 0, 1, 2, ... in the order frames are pushed
  const ImageF* image{nullptr};            ///< the grey image, when the source has one
  std::optional<SE3<double>> T_world_cam;  ///< ego pose: given for every frame or for none
};

/// Dense RoI features of one box (paper Eq. 3): one row per cell of `grid`, cell (r, c) at row
/// r * grid.cols + c, C channels. A network's C x H x W RoIAlign output is this, transposed. Rows
/// need not be unit vectors: the pipeline L2-normalises each row (features::normalise_rows)
/// before matching, so only their directions count.
struct RoiFeatures {
  features::RoiGrid grid{};
  features::FeatureMatrix features{};
};

/// A first-stage detector. Per frame: `detect(frame)` gives the detections (class, score, 2D box,
/// 3D box in the camera frame, optional uncertainty); `roi_features(frame, boxes, out)` fills
/// `out` with one RoiFeatures per box (resizing it), for boxes of that same frame.
template <class D>
concept Detector = requires(D& d, const PipelineFrame& frame, std::span<const Box2D<double>> boxes,
                            std::vector<RoiFeatures>& out) {
  { d.detect(frame) } -> std::convertible_to<FrameDetections>;
  { d.roi_features(frame, boxes, out) } -> std::same_as<void>;
};

}  // namespace badet
