// Pieces shared by the simulated-benchmark examples (sim_eval, badet_demo): the seed range
// option, the progress display, the ground-truth rule of the benchmark, and the JSON form of AP
// results.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "badet/eval/ap3d.hpp"
#include "badet/sim/render.hpp"

namespace badet::examples {

/// Progress over the frames of a seed range on stderr: on a terminal the frame counter is redrawn
/// in place; in a log (stderr not a terminal) each finished sequence is one line.
class SeedProgress {
 public:
  SeedProgress(std::uint64_t first, std::uint64_t last, int frames, bool quiet)
      : first_(first), last_(last), frames_(frames), quiet_(quiet), terminal_(isatty(STDERR_FILENO) != 0) {}

  void frame(std::uint64_t seed, int f) const {
    if (quiet_ || !terminal_) return;
    std::cerr << "\rseed " << seed << " (" << position(seed) << ") frame " << f + 1 << "/" << frames_ << "   "
              << std::flush;
  }

  void sequence_done(std::uint64_t seed) const {
    if (quiet_ || terminal_) return;
    std::cerr << "seed " << seed << " (" << position(seed) << "): " << frames_ << " frames" << std::endl;
  }

  /// Ends the redrawn line.
  void done() const {
    if (!quiet_ && terminal_) std::cerr << "\n";
  }

 private:
  std::string position(std::uint64_t seed) const {
    return std::to_string(seed - first_ + 1) + "/" + std::to_string(last_ - first_ + 1);
  }

  std::uint64_t first_, last_;
  int frames_;
  bool quiet_, terminal_;
};

/// The median of `v` (the mean of the two middle values for an even count; NaN when empty).
inline double median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/// The median wall time of `repeats` calls of `f`, in milliseconds.
template <class F>
double median_ms(int repeats, F&& f) {
  std::vector<double> t;
  for (int k = 0; k < repeats; ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  return median(t);
}

/// Parses "A-B" (inclusive) or "A"; false unless A <= B.
inline bool parse_range(const std::string& text, std::uint64_t& a, std::uint64_t& b) {
  try {
    const auto dash = text.find('-');
    if (dash == std::string::npos) {
      a = b = std::stoull(text);
    } else {
      a = std::stoull(text.substr(0, dash));
      b = std::stoull(text.substr(dash + 1));
    }
  } catch (const std::exception&) {
    return false;
  }
  return a <= b;
}

/// Which ground truths the benchmark ignores: less visible than `min_visibility`, fewer visible
/// pixels than `min_pixels`, or farther than `max_distance` (bird's-eye view) — the analogue of
/// Waymo's labels, which need LiDAR points (its top LiDAR reaches about 75 m).
struct GroundTruthRule {
  double min_visibility = 0.1;
  int min_pixels = 20;
  double max_distance = 80;

  bool ignored(const sim::GroundTruthObject& o) const {
    return o.visibility < min_visibility || o.visible_pixels < min_pixels || o.distance() > max_distance;
  }

  std::vector<eval::GroundTruthBox> boxes(const sim::Frame& frame) const {
    std::vector<eval::GroundTruthBox> g;
    g.reserve(frame.objects.size());
    for (const auto& o : frame.objects) g.push_back({o.box_cam, o.cls, ignored(o)});
    return g;
  }
};

/// NaN and infinity as JSON null.
inline nlohmann::json number_or_null(double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); }

inline nlohmann::json to_json(const eval::BandResult& b) {
  const auto num = number_or_null;
  nlohmann::json j{{"lo", b.lo}, {"hi", num(b.hi)}, {"num_gt", b.num_gt}, {"tp", b.tp}, {"fp", b.fp}};
  j["ap"] = nlohmann::json::array();
  j["aph"] = nlohmann::json::array();
  for (std::size_t t = 0; t < b.ap.size(); ++t) {
    j["ap"].push_back(num(b.ap[t]));
    j["aph"].push_back(num(b.aph[t]));
  }
  const auto& p = b.pose;
  j["pose"] = {{"count", p.count},
               {"depth_abs_mean", num(p.depth_abs_mean)},
               {"depth_abs_median", num(p.depth_abs_median)},
               {"depth_rel_mean", num(p.depth_rel_mean)},
               {"depth_mean", num(p.depth_mean)},
               {"lateral_abs_mean", num(p.lateral_abs_mean)},
               {"yaw_abs_mean", num(p.yaw_abs_mean)},
               {"yaw_abs_median", num(p.yaw_abs_median)},
               {"flip_rate", num(p.flip_rate)},
               {"l_abs_mean", num(p.l_abs_mean)},
               {"w_abs_mean", num(p.w_abs_mean)},
               {"h_abs_mean", num(p.h_abs_mean)}};
  return j;
}

inline nlohmann::json to_json(const eval::ApResult& r) {
  nlohmann::json j{{"iou_thresholds", r.iou_thresholds}, {"num_frames", r.num_frames},
                   {"num_detections", r.num_detections}};
  j["bands"] = nlohmann::json::array();
  for (const auto& b : r.bands) j["bands"].push_back(to_json(b));
  j["overall"] = to_json(r.overall);
  return j;
}

/// "[30, 50)" or "[50, inf)".
inline std::string band_label(const eval::BandResult& b) {
  char s[48];
  if (std::isfinite(b.hi)) {
    std::snprintf(s, sizeof s, "[%g, %g)", b.lo, b.hi);
  } else {
    std::snprintf(s, sizeof s, "[%g, inf)", b.lo);
  }
  return s;
}

}  // namespace badet::examples
