// Readers for KITTI tracking ground truth (label_02/SSSS.txt) and calibration (calib/SSSS.txt).
// Formats: ../shared/data/README.md and docs/conventions.md. Malformed input throws
// std::invalid_argument naming the file and line.
#pragma once

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "badet/common/error.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/camera.hpp"

namespace badet {

/// One row of a KITTI tracking label file.
struct KittiLabel {
  int frame{0};
  int track_id{-1};
  std::string type;        ///< Car, Van, Truck, Pedestrian, Person, Cyclist, Tram, Misc, DontCare
  double truncated{0};     ///< 0 (fully in the image) to 1; tracking labels use 0, 1, 2
  int occluded{0};         ///< 0 visible, 1 partly, 2 largely occluded, 3 unknown
  double alpha{0};         ///< observation angle
  Box2D<double> box2d{};   ///< image box in pixels
  Box3D<double> box3d{};   ///< 3D box, geometric centre in rectified camera coordinates
  bool is_dont_care() const { return type == "DontCare"; }
};

namespace detail {

inline std::string where_in(const std::filesystem::path& file, std::size_t line) {
  return file.string() + ":" + std::to_string(line);
}

}  // namespace detail

/// Reads a KITTI tracking label file: `frame track_id type truncated occluded alpha x1 y1 x2 y2
/// h w l x y z ry` per line. DontCare rows are kept (their 3D fields are placeholders).
inline std::vector<KittiLabel> read_kitti_labels(const std::filesystem::path& file) {
  std::ifstream in(file);
  detail::require(static_cast<bool>(in), "read_kitti_labels", "cannot open " + file.string());
  std::vector<KittiLabel> out;
  std::string line;
  for (std::size_t n = 1; std::getline(in, line); ++n) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream is(line);
    KittiLabel l;
    double x1, y1, x2, y2, h, w, len, x, y, z, ry;
    if (!(is >> l.frame >> l.track_id >> l.type >> l.truncated >> l.occluded >> l.alpha >> x1 >> y1 >> x2 >> y2 >>
          h >> w >> len >> x >> y >> z >> ry)) {
      detail::require(false, detail::where_in(file, n), "expected 17 fields");
    }
    l.box2d = {x1, y1, x2, y2};
    l.box3d = Box3D<double>::from_kitti(h, w, len, x, y, z, ry);
    if (!l.is_dont_care()) l.box3d.validate(detail::where_in(file, n));
    out.push_back(std::move(l));
  }
  return out;
}

/// Reads the `P2:` line (left colour camera) of a KITTI calibration file.
inline KittiProjection read_kitti_p2(const std::filesystem::path& file) {
  std::ifstream in(file);
  detail::require(static_cast<bool>(in), "read_kitti_p2", "cannot open " + file.string());
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("P2:", 0) == 0 || line.rfind("P2 ", 0) == 0) return parse_kitti_projection(line);
  }
  detail::require(false, "read_kitti_p2", "no P2 line in " + file.string());
  return {};
}

/// Projects the 8 corners of a box through a KITTI camera and returns their image bounding box,
/// or nullopt when any corner is at or behind the camera.
inline std::optional<Box2D<double>> project_box(const KittiProjection& P, const Box3D<double>& box) {
  const auto corners = box.corners();
  Box2D<double> out{1e300, 1e300, -1e300, -1e300};
  for (int i = 0; i < 8; ++i) {
    const auto px = P.camera.project(Eigen::Vector3d(corners.col(i) + P.t_cam_rect));
    if (!px) return std::nullopt;
    out.x1 = std::min(out.x1, px->x());
    out.y1 = std::min(out.y1, px->y());
    out.x2 = std::max(out.x2, px->x());
    out.y2 = std::max(out.y2, px->y());
  }
  return out;
}

}  // namespace badet
