// The peer implementations ransac_eval compares against (OpenCV when it was found at configure
// time, none otherwise). Each peer fits a 3x3 model (H mapping image A to B, or F with
// x_B^T F x_A = 0) to the putative matches and returns it with its inlier count.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace ransac_eval {

struct PeerFit {
  Eigen::Matrix3d model = Eigen::Matrix3d::Zero();
  int inliers = 0;
};

struct PeerSettings {
  double threshold = 3.0;
  double confidence = 0.999;
  int max_iterations = 10000;
};

using PeerFn = std::function<std::optional<PeerFit>(const std::vector<Eigen::Vector2d>& a,
                                                    const std::vector<Eigen::Vector2d>& b, const PeerSettings& s)>;

struct Peer {
  std::string name;
  PeerFn fit;
};

/// The peers for homographies (`homography` true) or fundamental matrices.
std::vector<Peer> peers(bool homography);
/// "OpenCV 4.6.0", or empty when no peer library was compiled in.
std::string peer_library();

}  // namespace ransac_eval
