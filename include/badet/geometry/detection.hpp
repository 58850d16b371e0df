// What a first-stage detector gives per object and frame: the contract between a network (or the
// simulated detector) and the rest of badet. A vocabulary type, on the geometry layer, so that the
// simulator and the evaluators use it without depending on the pipeline.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "badet/geometry/box3d.hpp"

namespace badet {

/// Object classes badet distinguishes. KITTI's "Car" maps to car; vans and trucks keep their own.
enum class ObjectClass { car, van, truck, pedestrian, cyclist, other };

/// One first-stage detection in one frame, in the camera frame of that frame.
struct Detection {
  ObjectClass cls{ObjectClass::car};
  double score{0};          ///< detector confidence; higher is more confident
  Box2D<double> box2d;      ///< image box, pixels
  Box3D<double> box3d;      ///< 3D box, camera frame (geometric centre, see box3d.hpp)
  /// Optional standard deviations of (x, y, z, l, w, h, yaw) as the detector reports them
  /// (a monocular network's depth uncertainty, for example). Absent: the consumer's default.
  std::optional<Eigen::Matrix<double, 7, 1>> sigma;
};

/// The detections of one frame.
using FrameDetections = std::vector<Detection>;

}  // namespace badet
