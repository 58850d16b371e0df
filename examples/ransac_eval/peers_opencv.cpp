// OpenCV's robust estimators as ransac_eval's peers: cv::findHomography and
// cv::findFundamentalMat with RANSAC, USAC_DEFAULT and USAC_MAGSAC, given the same threshold,
// confidence and iteration bound as badet.
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "peers.hpp"

namespace ransac_eval {
namespace {

std::vector<cv::Point2d> to_cv(const std::vector<Eigen::Vector2d>& x) {
  std::vector<cv::Point2d> out;
  out.reserve(x.size());
  for (const auto& p : x) out.emplace_back(p.x(), p.y());
  return out;
}

std::optional<PeerFit> pack(const cv::Mat& M, const cv::Mat& mask) {
  if (M.rows != 3 || M.cols != 3) return std::nullopt;  // no model (or several, for F)
  PeerFit fit;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) fit.model(r, c) = M.at<double>(r, c);
  }
  fit.inliers = cv::countNonZero(mask);
  return fit;
}

PeerFn homography(int method) {
  return [method](const std::vector<Eigen::Vector2d>& a, const std::vector<Eigen::Vector2d>& b, const PeerSettings& s) {
    cv::Mat mask;
    const cv::Mat H = cv::findHomography(to_cv(a), to_cv(b), method, s.threshold, mask, s.max_iterations, s.confidence);
    return pack(H, mask);
  };
}

PeerFn fundamental(int method) {
  return [method](const std::vector<Eigen::Vector2d>& a, const std::vector<Eigen::Vector2d>& b, const PeerSettings& s) {
    cv::Mat mask;
    const cv::Mat F =
        cv::findFundamentalMat(to_cv(a), to_cv(b), method, s.threshold, s.confidence, s.max_iterations, mask);
    return pack(F, mask);
  };
}

}  // namespace

std::vector<Peer> peers(bool is_homography) {
  if (is_homography) {
    return {{"cv RANSAC", homography(cv::RANSAC)},
            {"cv USAC_DEFAULT", homography(cv::USAC_DEFAULT)},
            {"cv USAC_MAGSAC", homography(cv::USAC_MAGSAC)}};
  }
  return {{"cv RANSAC", fundamental(cv::FM_RANSAC)},
          {"cv USAC_DEFAULT", fundamental(cv::USAC_DEFAULT)},
          {"cv USAC_MAGSAC", fundamental(cv::USAC_MAGSAC)}};
}

std::string peer_library() { return std::string("OpenCV ") + CV_VERSION; }

}  // namespace ransac_eval
