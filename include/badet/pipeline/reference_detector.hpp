// The reference detector: a minimal binding of badet's Detector concept (pipeline/detector.hpp),
// as an example of how a real network plugs in. Its first-stage boxes come from a box source
// (any callable from a PipelineFrame to FrameDetections): the SimulatedMonocularDetector on
// simulated video, or a detections file such as KITTI's PointRCNN files (KittiDetectionFile).
// Its RoI features are badet's default dense descriptor (features/descriptor.hpp) computed from
// the image pixels inside each 2D box; a network would return its RoIAlign features instead.
#pragma once

#include <algorithm>
#include <concepts>
#include <filesystem>
#include <map>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "badet/common/error.hpp"
#include "badet/eval/kitti_io.hpp"
#include "badet/features/descriptor.hpp"
#include "badet/features/roi.hpp"
#include "badet/geometry/camera.hpp"
#include "badet/pipeline/detector.hpp"

namespace badet {

/// Anything that gives the first-stage detections of a frame.
template <class S>
concept BoxSource = requires(S& s, const PipelineFrame& frame) {
  { s(frame) } -> std::convertible_to<FrameDetections>;
};

struct ReferenceDetectorOptions {
  /// RoI grid of the features, rows x cols cells over each 2D box. Smaller than the paper's
  /// 60 x 80 network grid: the descriptor's support grows with the cell, and matching cost grows
  /// with the square of the cell count.
  int rows = 12;
  int cols = 16;
  features::DenseDescriptorOptions descriptor{};

  bool is_valid(std::string* why = nullptr) const {
    if (rows < 1 || cols < 1) {
      if (why != nullptr) *why = "rows and cols must be >= 1";
      return false;
    }
    return descriptor.is_valid(why);
  }
};

/// The box the reference detector pools RoI features on: `box` clipped to a w x h image, so that
/// no cell lies outside it; a box (nearly) outside the image keeps a one-pixel footprint at the
/// border. badet.pipeline.ReferenceDetector (Python) pools on the same boxes.
inline Box2D<double> clip_roi_box(Box2D<double> b, double w, double h) {
  b.x1 = std::clamp(b.x1, 0.0, w);
  b.x2 = std::clamp(b.x2, 0.0, w);
  b.y1 = std::clamp(b.y1, 0.0, h);
  b.y2 = std::clamp(b.y2, 0.0, h);
  if (b.x2 - b.x1 < 1) {
    b.x1 = std::min(b.x1, w - 1);
    b.x2 = b.x1 + 1;
  }
  if (b.y2 - b.y1 < 1) {
    b.y1 = std::min(b.y1, h - 1);
    b.y2 = b.y1 + 1;
  }
  return b;
}

template <BoxSource Source>
class ReferenceDetector {
 public:
  explicit ReferenceDetector(Source source, const ReferenceDetectorOptions& options = {})
      : source_(std::move(source)), options_(options) {
    std::string why;
    const bool valid = options.is_valid(&why);
    detail::require(valid, "ReferenceDetector", "options: " + why);
  }

  FrameDetections detect(const PipelineFrame& frame) { return source_(frame); }

  /// The dense descriptor on a rows x cols grid over each box (clipped to the image). The
  /// gradient pyramid is built once per frame and shared by its boxes.
  void roi_features(const PipelineFrame& frame, std::span<const Box2D<double>> boxes, std::vector<RoiFeatures>& out) {
    constexpr std::string_view where = "ReferenceDetector::roi_features";
    detail::require(frame.image != nullptr && frame.image->size() > 0, where,
                    "frame.image is needed: the reference detector computes its features from pixels");
    if (pyramid_frame_ != frame.index || pyramid_.empty()) {
      pyramid_.build(*frame.image, options_.descriptor.orientations);
      pyramid_frame_ = frame.index;
    }
    const double w = static_cast<double>(frame.image->cols());
    const double h = static_cast<double>(frame.image->rows());
    out.resize(boxes.size());
    for (std::size_t k = 0; k < boxes.size(); ++k) {
      const Box2D<double> b = clip_roi_box(boxes[k], w, h);
      out[k].grid = features::RoiGrid(b, options_.rows, options_.cols);
      features::dense_descriptor(pyramid_, out[k].grid, options_.descriptor, out[k].features);
    }
  }

 private:
  Source source_;
  ReferenceDetectorOptions options_;
  features::GradientPyramid pyramid_;
  int pyramid_frame_{-1};
};

/// A box source reading a KITTI-format detections file (AB3DMOT's PointRCNN files: `frame,
/// type, x1, y1, x2, y2, score, h, w, l, x, y, z, ry, alpha`). Frames without a row have no
/// detections. The file's raw scores are kept (they are logits, not probabilities).
///
/// The file's 3D boxes are in KITTI's rectified reference frame; the pipeline's camera is the
/// projection `P` (KITTI's P2 for the colour images: read_kitti_p2), whose centre is offset from
/// that frame by `P.t_cam_rect` (about 6 cm along x for P2, 2 px at 20 m). Each box is moved by
/// that offset into the camera's frame, where `P.camera` projects it onto the file's 2D box;
/// subtract `P.t_cam_rect` from output boxes to compare them with KITTI labels.
class KittiDetectionFile {
 public:
  KittiDetectionFile(const std::filesystem::path& file, const KittiProjection& P) : projection_(P) {
    for (const auto& d : eval::read_kitti_detections(file)) {
      Detection det;
      det.cls = d.type == 1 ? ObjectClass::pedestrian : d.type == 3 ? ObjectClass::cyclist : ObjectClass::car;
      det.score = d.score;
      det.box2d = d.box2d;
      det.box3d = d.box3d;
      det.box3d.center += P.t_cam_rect;
      by_frame_[d.frame].push_back(det);
    }
  }

  /// The camera the boxes are in (pass `projection().camera` to the pipeline).
  const KittiProjection& projection() const { return projection_; }

  FrameDetections operator()(const PipelineFrame& frame) const {
    const auto it = by_frame_.find(frame.index);
    return it == by_frame_.end() ? FrameDetections{} : it->second;
  }

 private:
  KittiProjection projection_;
  std::map<int, FrameDetections> by_frame_;
};

}  // namespace badet
