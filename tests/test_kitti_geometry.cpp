// Real-data check of the box, camera and calibration conventions: KITTI's 3D labels, projected
// through P2, must land on KITTI's independently annotated 2D boxes.
#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include <doctest/doctest.h>

#include "badet/eval/kitti_io.hpp"
#include "badet/geometry/iou.hpp"
#include "badet/pipeline/reference_detector.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;

TEST_CASE("KITTI 3D labels projected through P2 match the annotated 2D boxes") {
  const auto data = badet::test::data_dir();
  if (!data || !fs::is_directory(*data / "kitti-tracking" / "label_02")) {
    MESSAGE("skipped: KITTI tracking data not found (set BADET_DATA_DIR to the shared data folder)");
    return;
  }
  const fs::path root = *data / "kitti-tracking";
  std::vector<double> ious;
  int sequences = 0;
  for (const auto& entry : fs::directory_iterator(root / "label_02")) {
    const std::string seq = entry.path().stem().string();
    const auto P2 = badet::eval::read_kitti_p2(root / "calib" / (seq + ".txt"));
    CHECK(P2.camera.fx > 500.0);
    for (const auto& label : badet::eval::read_kitti_labels(entry.path())) {
      // Fully visible, untruncated vehicles: their 2D box is the tight box of the projection.
      if (label.type != "Car" || label.truncated != 0 || label.occluded != 0) continue;
      const auto projected = badet::eval::project_box(P2, label.box3d);
      REQUIRE(projected.has_value());
      ious.push_back(badet::iou_2d(*projected, label.box2d));
    }
    ++sequences;
  }
  REQUIRE(sequences >= 1);
  REQUIRE(ious.size() >= 1000);
  std::sort(ious.begin(), ious.end());
  const double median = ious[ious.size() / 2];
  const double p10 = ious[ious.size() / 10];
  MESSAGE("KITTI projection check: " << ious.size() << " cars in " << sequences << " sequences, median 2D IoU "
                                     << median << ", 10th percentile " << p10);
  CHECK(median > 0.95);
  CHECK(p10 > 0.9);
}

TEST_CASE("KittiDetectionFile gives PointRCNN's boxes in P2's camera frame, where they project onto its 2D boxes") {
  const auto data = badet::test::data_dir();
  if (!data || !fs::is_directory(*data / "kitti-tracking" / "detections" / "pointrcnn_Car")) {
    MESSAGE("skipped: KITTI detections not found (set BADET_DATA_DIR to the shared data folder)");
    return;
  }
  const fs::path root = *data / "kitti-tracking";
  // PointRCNN's 2D boxes are the image boxes of its 3D boxes through P2, so with the offset
  // t_cam_rect applied they agree to rounding; without it (the boxes left in the rectified frame)
  // every box is about 2 px off sideways.
  std::vector<double> ious_camera, ious_rect;
  for (const auto& entry : fs::directory_iterator(root / "detections" / "pointrcnn_Car")) {
    const std::string seq = entry.path().stem().string();
    const auto P2 = badet::eval::read_kitti_p2(root / "calib" / (seq + ".txt"));
    const badet::KittiDetectionFile file(entry.path(), P2);
    CHECK(file.projection().t_cam_rect.isApprox(P2.t_cam_rect));
    const badet::KittiProjection no_offset{P2.camera, Eigen::Vector3d::Zero(), P2.P};
    for (int frame = 0; frame < 100; ++frame) {
      badet::PipelineFrame f;
      f.index = frame;
      for (const auto& d : file(f)) {
        // Confident boxes whose projection lies inside the image (the file's 2D boxes are clipped).
        if (d.score < 5) continue;
        const auto camera = badet::eval::project_box(no_offset, d.box3d);
        const auto rect = badet::eval::project_box(no_offset, badet::Box3D<double>{
                                                                  d.box3d.center - P2.t_cam_rect, d.box3d.l,
                                                                  d.box3d.w, d.box3d.h, d.box3d.yaw});
        if (!camera || !rect || camera->x1 < 1 || camera->y1 < 1 || camera->x2 > 1240 || camera->y2 > 373) continue;
        ious_camera.push_back(badet::iou_2d(*camera, d.box2d));
        ious_rect.push_back(badet::iou_2d(*rect, d.box2d));
      }
    }
  }
  REQUIRE(ious_camera.size() >= 200);
  std::sort(ious_camera.begin(), ious_camera.end());
  std::sort(ious_rect.begin(), ious_rect.end());
  const double median_camera = ious_camera[ious_camera.size() / 2];
  const double median_rect = ious_rect[ious_rect.size() / 2];
  MESSAGE("KittiDetectionFile: " << ious_camera.size() << " boxes, median 2D IoU " << median_camera
                                 << " in the camera frame, " << median_rect << " left in the rectified frame");
  CHECK(median_camera > 0.999);
  CHECK(ious_camera[ious_camera.size() / 10] > 0.99);
  CHECK(median_rect < 0.99);
}

TEST_CASE("KITTI readers reject malformed files with the file and line in the message") {
  const fs::path dir = fs::temp_directory_path() / "badet_kitti_io_test";
  fs::create_directories(dir);
  {
    std::ofstream(dir / "bad.txt") << "0 1 Car 0 0 -1.5 10 20 30 40 1.5 1.6 3.9 1.0 1.7 20.0 0.1\n"
                                   << "1 1 Car 0 0 -1.5 10 20 30\n";
  }
  CHECK_THROWS_WITH_AS(badet::eval::read_kitti_labels(dir / "bad.txt"), doctest::Contains("bad.txt:2"),
                       std::invalid_argument);
  {
    std::ofstream(dir / "neg.txt") << "0 1 Car 0 0 -1.5 10 20 30 40 1.5 -1.6 3.9 1.0 1.7 20.0 0.1\n";
  }
  CHECK_THROWS_WITH_AS(badet::eval::read_kitti_labels(dir / "neg.txt"), doctest::Contains("w must be"),
                       std::invalid_argument);
  {
    std::ofstream(dir / "calib.txt") << "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n";
  }
  CHECK_THROWS_WITH_AS(badet::eval::read_kitti_p2(dir / "calib.txt"), doctest::Contains("no P2"), std::invalid_argument);
  CHECK_THROWS_AS(badet::eval::read_kitti_labels(dir / "missing.txt"), std::invalid_argument);
  fs::remove_all(dir);
}
