// badet's RANSAC on real image pairs (laid out like ../shared/data/ransac: homography/ and
// fundamental/, rows "xA yA 1 xB yB 1 label"). The estimators see only the putative matches
// (label 0); the hand-annotated correspondences (label 1) are used only to score the model:
//  - homography: the mean A-to-B reprojection error |x_B - pi(H x_A)| in pixels;
//  - fundamental: the mean symmetric epipolar distance (d(x_B, F x_A) + d(x_A, F^T x_B)) / 2.
// For each pair: that error, the inlier count, the iterations and the time per call (median of
// --repeats calls); the same for OpenCV's methods when built with it, on the same input with the
// same threshold, confidence and iteration bound. Prints a table, or one JSON object with --json.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include "../example_common.hpp"
#include "badet/ransac/fundamental.hpp"
#include "badet/ransac/homography.hpp"
#include "peers.hpp"

namespace fs = std::filesystem;
using badet::examples::median;
using badet::examples::median_ms;
using Vec2 = Eigen::Vector2d;

namespace {

struct Pair {
  std::string name;
  std::vector<Vec2> a, b;        // putative matches (label 0)
  std::vector<Vec2> gt_a, gt_b;  // hand-annotated correspondences (label 1)
  Eigen::Matrix3d gt_model;      // as we use it: H from A to B, or F with x_B^T F x_A = 0
};

struct MethodResult {
  std::string method;
  bool ok = false;
  double gt_error = std::numeric_limits<double>::quiet_NaN();
  int inliers = 0;
  int iterations = -1;  // -1 where the peer does not report it
  double ms_per_call = 0;
};

double mean(const std::vector<double>& v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  double s = 0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

Eigen::Matrix3d read_matrix(const fs::path& p) {
  std::ifstream in(p);
  Eigen::Matrix3d M;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      if (!(in >> M(r, c))) throw std::runtime_error("cannot read a 3x3 matrix from " + p.string());
    }
  }
  return M;
}

Pair read_pair(const fs::path& pts, bool homography) {
  Pair pair;
  pair.name = pts.stem().string();
  pair.name = pair.name.substr(0, pair.name.size() - 4);  // strip "_pts"
  std::ifstream in(pts);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    double xa, ya, wa, xb, yb, wb, label;
    if (!(ls >> xa >> ya >> wa >> xb >> yb >> wb >> label)) continue;
    if (label == 1) {
      pair.gt_a.emplace_back(xa, ya);
      pair.gt_b.emplace_back(xb, yb);
    } else {
      pair.a.emplace_back(xa, ya);
      pair.b.emplace_back(xb, yb);
    }
  }
  const fs::path model = pts.parent_path() / (pair.name + "_model.txt");
  const Eigen::Matrix3d M = read_matrix(model);
  // The data set's homography maps B to A, and its F must be transposed (see the data README).
  pair.gt_model = homography ? Eigen::Matrix3d(M.inverse()) : Eigen::Matrix3d(M.transpose());
  return pair;
}

std::vector<Pair> read_pairs(const fs::path& dir, bool homography) {
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n.size() > 8 && n.ends_with("_pts.txt")) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  std::vector<Pair> pairs;
  for (const auto& f : files) pairs.push_back(read_pair(f, homography));
  return pairs;
}

double gt_error(const Pair& p, const Eigen::Matrix3d& M, bool homography) {
  std::vector<double> e;
  for (std::size_t i = 0; i < p.gt_a.size(); ++i) {
    const Eigen::Vector3d a = p.gt_a[i].homogeneous();
    const Eigen::Vector3d b = p.gt_b[i].homogeneous();
    if (homography) {
      e.push_back(((M * a).hnormalized() - p.gt_b[i]).norm());
    } else {
      const Eigen::Vector3d l2 = M * a;              // epipolar line of a in image B
      const Eigen::Vector3d l1 = M.transpose() * b;  // epipolar line of b in image A
      const double r = b.dot(l2);
      e.push_back(0.5 * (std::abs(r) / l2.head<2>().norm() + std::abs(r) / l1.head<2>().norm()));
    }
  }
  return mean(e);
}

// badet's error on a pair is the mean over `seeds` sampler seeds (opt.seed, opt.seed + 1, ...): one
// seed's result on a pair with several near-equal optima is a draw, not a property of the method.
// Inliers, iterations and time are the first seed's.
std::vector<MethodResult> run_pair(const Pair& p, bool homography, const badet::ransac::RansacOptions& opt,
                                   const ransac_eval::PeerSettings& ps, int repeats, int seeds) {
  std::vector<MethodResult> out;
  for (const auto scoring : {badet::ransac::Scoring::msac, badet::ransac::Scoring::magsac}) {
    auto o = opt;
    o.scoring = scoring;
    MethodResult r;
    r.method = scoring == badet::ransac::Scoring::msac ? "badet MSAC" : "badet MAGSAC++";
    auto fit = [&] {
      return homography ? badet::ransac::find_homography(p.a, p.b, o) : badet::ransac::find_fundamental(p.a, p.b, o);
    };
    const auto res = fit();
    r.ok = res.ok();
    r.inliers = res.stats.num_inliers;
    double error_sum = r.ok ? gt_error(p, res.model, homography) : 0.0;
    for (int s = 1; s < seeds && r.ok; ++s) {
      o.seed = opt.seed + static_cast<std::uint64_t>(s);
      const auto rs = fit();
      r.ok = rs.ok();
      if (r.ok) error_sum += gt_error(p, rs.model, homography);
    }
    o.seed = opt.seed;
    if (r.ok) r.gt_error = error_sum / seeds;
    r.iterations = res.stats.iterations;
    r.ms_per_call = median_ms(repeats, fit);
    out.push_back(r);
  }
  for (const auto& peer : ransac_eval::peers(homography)) {
    MethodResult r;
    r.method = peer.name;
    const auto fit = peer.fit(p.a, p.b, ps);
    r.ok = fit.has_value();
    if (fit) {
      r.gt_error = gt_error(p, fit->model, homography);
      r.inliers = fit->inliers;
    }
    r.ms_per_call = median_ms(repeats, [&] { return peer.fit(p.a, p.b, ps); });
    out.push_back(r);
  }
  return out;
}

struct Summary {
  std::string method;
  double mean_error = 0, median_error = 0, mean_ms = 0;
  int failures = 0;
};

nlohmann::json to_json(const MethodResult& r) {
  nlohmann::json j{{"method", r.method}, {"ok", r.ok}, {"inliers", r.inliers}, {"ms_per_call", r.ms_per_call}};
  j["gt_error_px"] = r.ok ? nlohmann::json(r.gt_error) : nlohmann::json(nullptr);
  j["iterations"] = r.iterations >= 0 ? nlohmann::json(r.iterations) : nlohmann::json(nullptr);
  return j;
}

// Runs one problem kind; prints its table (unless json) and returns its JSON.
nlohmann::json run_kind(const fs::path& dir, bool homography, const badet::ransac::RansacOptions& opt,
                        const ransac_eval::PeerSettings& ps, int repeats, int seeds, bool json) {
  const auto pairs = read_pairs(dir, homography);
  const char* kind = homography ? "homography" : "fundamental";
  std::vector<std::vector<MethodResult>> all;
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    std::cerr << "[" << kind << " " << k + 1 << "/" << pairs.size() << "] " << pairs[k].name << "\n";
    all.push_back(run_pair(pairs[k], homography, opt, ps, repeats, seeds));
  }
  std::vector<Summary> sums;
  if (!all.empty()) {
    for (std::size_t m = 0; m < all[0].size(); ++m) {
      Summary s;
      s.method = all[0][m].method;
      std::vector<double> errs, ms;
      for (const auto& pr : all) {
        if (pr[m].ok) errs.push_back(pr[m].gt_error);
        else ++s.failures;
        ms.push_back(pr[m].ms_per_call);
      }
      s.mean_error = mean(errs);
      s.median_error = median(errs);
      s.mean_ms = mean(ms);
      sums.push_back(s);
    }
  }
  nlohmann::json j;
  j["error_measure"] = homography ? "mean A-to-B reprojection error of the hand-annotated correspondences (px)"
                                  : "mean symmetric epipolar distance of the hand-annotated correspondences (px)";
  nlohmann::json jp = nlohmann::json::array();
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    nlohmann::json row{{"pair", pairs[k].name},
                       {"putative", pairs[k].a.size()},
                       {"annotated", pairs[k].gt_a.size()},
                       {"ground_truth_model_error_px", gt_error(pairs[k], pairs[k].gt_model, homography)}};
    for (const auto& r : all[k]) row["methods"].push_back(to_json(r));
    jp.push_back(row);
  }
  j["pairs"] = jp;
  for (const auto& s : sums) {
    j["summary"].push_back({{"method", s.method},
                            {"mean_gt_error_px", s.mean_error},
                            {"median_gt_error_px", s.median_error},
                            {"mean_ms_per_call", s.mean_ms},
                            {"failures", s.failures}});
  }
  if (json) return j;

  std::printf("\n%s: %zu pairs; error = %s\n", kind, pairs.size(), j["error_measure"].get<std::string>().c_str());
  std::printf("%-14s %5s %6s %-16s %9s %7s %6s %9s\n", "pair", "n", "gt(px)", "method", "err(px)", "inliers", "iters",
              "ms/call");
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    for (std::size_t m = 0; m < all[k].size(); ++m) {
      const auto& r = all[k][m];
      std::printf("%-14s %5zu %6.2f %-16s %9.3f %7d %6s %9.3f\n", m == 0 ? pairs[k].name.c_str() : "",
                  pairs[k].a.size(), gt_error(pairs[k], pairs[k].gt_model, homography), r.method.c_str(),
                  r.ok ? r.gt_error : std::nan(""), r.inliers,
                  r.iterations >= 0 ? std::to_string(r.iterations).c_str() : "-", r.ms_per_call);
    }
  }
  std::printf("%-16s %10s %10s %10s %9s %12s\n", "summary", "mean err", "median err", "ms/call", "failures",
              "badet/method time");
  for (const auto& s : sums) {
    std::printf("%-16s %10.3f %10.3f %10.3f %9d %12.2f\n", s.method.c_str(), s.mean_error, s.median_error, s.mean_ms,
                s.failures, sums[0].mean_ms / s.mean_ms);
  }
  return j;
}

fs::path default_data_dir() {
  if (const char* env = std::getenv("BADET_DATA_DIR")) return fs::path(env) / "ransac";
  return fs::path("..") / "shared" / "data" / "ransac";
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"badet RANSAC on real image pairs, with OpenCV's estimators side by side when available"};
  fs::path data = default_data_dir();
  bool json = false;
  int repeats = 20;
  int seeds = 1;
  badet::ransac::RansacOptions opt;
  double threshold_h = 3.0, threshold_f = 3.0;
  app.add_option("dir", data, "folder with homography/ and fundamental/ (default: $BADET_DATA_DIR/ransac)");
  app.add_option("--threshold-h", threshold_h, "inlier threshold for homographies, px")->check(CLI::PositiveNumber);
  app.add_option("--threshold-f", threshold_f, "inlier threshold for fundamental matrices, px")
      ->check(CLI::PositiveNumber);
  app.add_option("--confidence", opt.confidence, "RANSAC confidence, for every method")->check(CLI::Range(0.5, 0.999999));
  app.add_option("--max-iterations", opt.max_iterations, "iteration bound, for every method")
      ->check(CLI::PositiveNumber);
  app.add_option("--seed", opt.seed, "badet's sampler seed");
  app.add_option("--seeds", seeds, "badet's error per pair is the mean over this many seeds from --seed")
      ->check(CLI::PositiveNumber);
  app.add_option("--repeats", repeats, "calls per method and pair; the time is their median")
      ->check(CLI::PositiveNumber);
  app.add_flag("--json", json, "print one JSON object instead of tables");
  CLI11_PARSE(app, argc, argv);

  try {
    const bool have_h = fs::is_directory(data / "homography");
    const bool have_f = fs::is_directory(data / "fundamental");
    if (!have_h && !have_f) {
      std::cerr << "no homography/ or fundamental/ under " << data << " (pass DIR or set BADET_DATA_DIR)\n";
      return 2;
    }
    const std::string peer = ransac_eval::peer_library();
    nlohmann::json out;
    out["settings"] = {{"threshold_h_px", threshold_h},  {"threshold_f_px", threshold_f},
                       {"confidence", opt.confidence},    {"max_iterations", opt.max_iterations},
                       {"repeats", repeats},              {"seed", opt.seed}, {"seeds", seeds},
                       {"peer", peer.empty() ? nlohmann::json(nullptr) : nlohmann::json(peer)}};
    if (!json) {
      std::printf("badet ransac_eval: threshold H %.2f px, F %.2f px, confidence %.4g, max iterations %d, %d calls "
                  "per time; peer: %s\n",
                  threshold_h, threshold_f, opt.confidence, opt.max_iterations, repeats,
                  peer.empty() ? "none (built without OpenCV)" : peer.c_str());
    }
    if (have_h) {
      auto o = opt;
      o.threshold = threshold_h;
      out["homography"] = run_kind(data / "homography", true, o, {threshold_h, opt.confidence, opt.max_iterations},
                                   repeats, seeds, json);
    }
    if (have_f) {
      auto o = opt;
      o.threshold = threshold_f;
      out["fundamental"] = run_kind(data / "fundamental", false, o, {threshold_f, opt.confidence, opt.max_iterations},
                                    repeats, seeds, json);
    }
    if (json) std::cout << out.dump(2) << "\n";
    std::fflush(stdout);
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
