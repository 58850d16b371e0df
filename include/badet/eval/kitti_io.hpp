// Readers for KITTI tracking ground truth (label_02/SSSS.txt), calibration (calib/SSSS.txt) and
// the PointRCNN detections distributed with AB3DMOT (detections/pointrcnn_Car/SSSS.txt), and a
// reader and writer for the KITTI tracking result format the devkit reads. Formats:
// ../shared/data/README.md, docs/conventions.md and docs/tracking.md. Malformed input throws
// std::invalid_argument naming the file and line.
#pragma once

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <span>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "badet/common/error.hpp"
#include "badet/geometry/box3d.hpp"
#include "badet/geometry/camera.hpp"

namespace badet::eval {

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
  badet::detail::require(static_cast<bool>(in), "read_kitti_labels", "cannot open " + file.string());
  std::vector<KittiLabel> out;
  std::string line;
  for (std::size_t n = 1; std::getline(in, line); ++n) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream is(line);
    KittiLabel l;
    double x1, y1, x2, y2, h, w, len, x, y, z, ry;
    if (!(is >> l.frame >> l.track_id >> l.type >> l.truncated >> l.occluded >> l.alpha >> x1 >> y1 >> x2 >> y2 >>
          h >> w >> len >> x >> y >> z >> ry)) {
      badet::detail::require(false, detail::where_in(file, n), "expected 17 fields");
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
  badet::detail::require(static_cast<bool>(in), "read_kitti_p2", "cannot open " + file.string());
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("P2:", 0) == 0 || line.rfind("P2 ", 0) == 0) return parse_kitti_projection(line);
  }
  badet::detail::require(false, "read_kitti_p2", "no P2 line in " + file.string());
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

/// One detection of a KITTI detection file.
struct KittiDetection {
  int frame{0};
  int type{2};            ///< AB3DMOT's class code: 1 Pedestrian, 2 Car, 3 Cyclist
  Box2D<double> box2d{};  ///< image box in pixels
  double score{0};        ///< detector confidence (PointRCNN: a raw logit)
  Box3D<double> box3d{};  ///< 3D box, geometric centre in rectified camera coordinates
  double alpha{0};        ///< observation angle
};

/// Reads a comma-separated detection file, `frame, type, x1, y1, x2, y2, score, h, w, l, x, y,
/// z, ry, alpha` per line with (x, y, z) the bottom centre, sorted by frame.
inline std::vector<KittiDetection> read_kitti_detections(const std::filesystem::path& file) {
  std::ifstream in(file);
  badet::detail::require(static_cast<bool>(in), "read_kitti_detections", "cannot open " + file.string());
  std::vector<KittiDetection> out;
  std::string line;
  for (std::size_t n = 1; std::getline(in, line); ++n) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    std::istringstream is(line);
    KittiDetection d;
    double x1, y1, x2, y2, h, w, len, x, y, z, ry;
    if (!(is >> d.frame >> d.type >> x1 >> y1 >> x2 >> y2 >> d.score >> h >> w >> len >> x >> y >> z >> ry >>
          d.alpha)) {
      badet::detail::require(false, detail::where_in(file, n), "expected 15 comma-separated fields");
    }
    std::string rest;
    badet::detail::require(!(is >> rest), detail::where_in(file, n), "expected 15 fields, got more");
    badet::detail::require(d.frame >= 0, detail::where_in(file, n), "frame must be >= 0");
    badet::detail::require_finite(d.score, detail::where_in(file, n), "score");
    d.box2d = {x1, y1, x2, y2};
    d.box2d.validate(detail::where_in(file, n));
    d.box3d = Box3D<double>::from_kitti(h, w, len, x, y, z, ry);
    d.box3d.validate(detail::where_in(file, n));
    out.push_back(d);
  }
  std::stable_sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.frame < b.frame; });
  return out;
}

/// One row of a KITTI tracking result file (the label format with a score appended).
struct KittiTrackingResult {
  int frame{0};
  int track_id{-1};
  std::string type{"Car"};
  double alpha{-10};       ///< observation angle (-10 when unknown)
  Box2D<double> box2d{};   ///< image box: the devkit uses it for DontCare and the 25 px height rule
  Box3D<double> box3d{};   ///< geometric centre; written as the KITTI bottom centre
  double score{0};
};

/// Writes result rows as `frame track_id type -1 -1 alpha x1 y1 x2 y2 h w l x y z ry score`
/// (truncation and occlusion unknown, (x, y, z) the bottom centre), the format of the KITTI
/// tracking devkit and of AB3DMOT's evaluation.
inline void write_kitti_tracking_results(const std::filesystem::path& file,
                                         std::span<const KittiTrackingResult> rows) {
  std::ofstream out(file);
  badet::detail::require(static_cast<bool>(out), "write_kitti_tracking_results", "cannot open " + file.string());
  char buf[512];
  for (const auto& r : rows) {
    badet::detail::require(r.type.find_first_of(" \t\n") == std::string::npos && !r.type.empty(),
                    "write_kitti_tracking_results", "type must be one word, got '" + r.type + "'");
    const auto c = r.box3d.kitti_bottom_center();
    std::snprintf(buf, sizeof(buf), "%d %d %s -1 -1 %.6f %.4f %.4f %.4f %.4f %.6f %.6f %.6f %.6f %.6f %.6f %.6f %.6f\n",
                  r.frame, r.track_id, r.type.c_str(), r.alpha, r.box2d.x1, r.box2d.y1, r.box2d.x2, r.box2d.y2,
                  r.box3d.h, r.box3d.w, r.box3d.l, c.x(), c.y(), c.z(), r.box3d.yaw, r.score);
    out << buf;
  }
  badet::detail::require(static_cast<bool>(out), "write_kitti_tracking_results", "write failed for " + file.string());
}

/// Reads a KITTI tracking result file (18 fields per line, as written above).
inline std::vector<KittiTrackingResult> read_kitti_tracking_results(const std::filesystem::path& file) {
  std::ifstream in(file);
  badet::detail::require(static_cast<bool>(in), "read_kitti_tracking_results", "cannot open " + file.string());
  std::vector<KittiTrackingResult> out;
  std::string line;
  for (std::size_t n = 1; std::getline(in, line); ++n) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream is(line);
    KittiTrackingResult r;
    double trunc, occ, x1, y1, x2, y2, h, w, len, x, y, z, ry;
    if (!(is >> r.frame >> r.track_id >> r.type >> trunc >> occ >> r.alpha >> x1 >> y1 >> x2 >> y2 >> h >> w >> len >>
          x >> y >> z >> ry >> r.score)) {
      badet::detail::require(false, detail::where_in(file, n), "expected 18 fields");
    }
    badet::detail::require_finite(r.score, detail::where_in(file, n), "score");
    r.box2d = {x1, y1, x2, y2};
    r.box2d.validate(detail::where_in(file, n));
    r.box3d = Box3D<double>::from_kitti(h, w, len, x, y, z, ry);
    r.box3d.validate(detail::where_in(file, n));
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace badet::eval
