// The geometry hot paths allocate nothing: every global allocation in this executable is
// counted, and the calls below must leave the count unchanged.
#include <random>

#include <doctest/doctest.h>

#include "badet/geometry/camera.hpp"
#include "badet/geometry/iou.hpp"
#include "badet/geometry/se3.hpp"
#include "badet/geometry/yaw_pose.hpp"
#include "alloc_counter.hpp"

TEST_CASE("Lie-group, camera and IoU calls do not allocate") {
  using Vector6d = Eigen::Matrix<double, 6, 1>;
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n;
  Vector6d xi;
  for (int k = 0; k < 6; ++k) xi[k] = n(rng);
  const badet::PinholeCamera<double> cam(700, 700, 600, 180);
  const auto a = badet::Box3D<double>::from_kitti(1.5, 1.8, 4.0, 1.0, 1.6, 20.0, 0.1);
  const auto b = badet::Box3D<double>::from_kitti(1.6, 1.7, 3.9, 1.3, 1.6, 20.5, 0.5);
  double sink = 0;

  const badet::test::AllocationScope allocs;
  for (int rep = 0; rep < 100; ++rep) {
    Eigen::Matrix<double, 6, 6> J6, J6b;
    Eigen::Matrix<double, 3, 6> J36;
    Eigen::Matrix<double, 2, 6> J26;
    Eigen::Matrix3d J3;
    const auto T = badet::SE3<double>::exp(xi, &J6);
    sink += T.log(&J6b).sum() + T.compose(T, &J6, &J6b).translation().sum() + T.inverse(&J6).translation().sum();
    sink += T.act(Eigen::Vector3d(1, 2, 3), &J36, &J3).sum();
    Eigen::Matrix<double, 6, 4> J64;
    const badet::YawPose<double> pose(Eigen::Vector3d(1, 1.5, 20), 0.3);
    sink += pose.to_se3(&J64).translation().sum();
    if (const auto px = cam.project(pose.to_se3(), Eigen::Vector3d(0.5, 0.2, 1.0), &J26)) sink += px->sum();
    sink += badet::iou_3d(a, b) + badet::giou_3d(a, b) + badet::iou_bev(a, b);
  }
  CHECK(allocs.count() == 0);
  CHECK(sink != 0.0);
}
