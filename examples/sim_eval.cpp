// The simulated benchmark's first stage: renders the sequences of a list of seeds, runs the
// SimulatedMonocularDetector on every frame, and prints 3D AP / APH at IoU 0.7 and 0.5 and the
// pose errors by distance band ([0, 30), [30, 50), [50, inf) m), with the time per rendered frame.
// Ground truths with visibility below --ignore-visibility or fewer than --ignore-pixels visible
// pixels, or farther than --max-distance (bird's-eye view), are ignored: the analogue of Waymo's
// labels, which need LiDAR points (its top LiDAR reaches about 75 m).
// ctest: --seeds 0-0 --frames 20
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "example_common.hpp"
#include "badet/eval/ap3d.hpp"
#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"


int main(int argc, char** argv) {
  CLI::App app{"badet simulated benchmark: render, simulated monocular detector, 3D AP/APH by distance"};
  std::string seeds = "0-19";
  std::string json_path;
  int frames = 150;
  bool no_render = false;
  bool quiet = false;
  std::uint64_t detector_seed = 0;
  badet::examples::GroundTruthRule rule;
  app.add_option("--seeds", seeds, "seed range A-B (inclusive) or one seed");
  app.add_option("--frames", frames, "frames per sequence")->check(CLI::Range(1, 100000));
  app.add_option("--json", json_path, "write the results as JSON to this file");
  app.add_option("--detector-seed", detector_seed, "seed of the simulated detector");
  app.add_option("--ignore-visibility", rule.min_visibility, "ignore ground truth less visible than this")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--ignore-pixels", rule.min_pixels, "ignore ground truth with fewer visible pixels")
      ->check(CLI::Range(0, 1000000));
  app.add_option("--max-distance", rule.max_distance, "ignore ground truth farther than this (m)")->check(CLI::PositiveNumber);
  app.add_flag("--no-render", no_render, "skip shading (ground truth and visibility only; no timing of images)");
  app.add_flag("--quiet", quiet, "no progress display");
  CLI11_PARSE(app, argc, argv);

  std::uint64_t first = 0, last = 0;
  if (!badet::examples::parse_range(seeds, first, last)) {
    std::cerr << "error: --seeds must be A-B with A <= B\n";
    return 1;
  }
  try {
    badet::sim::SequenceOptions so;
    so.num_frames = frames;
    so.render = !no_render;
    const badet::sim::SimulatedMonocularDetector detector({}, detector_seed);
    badet::eval::ApEvaluator evaluator;
    double render_seconds = 0;
    long rendered = 0;
    int city = 0, highway = 0;
    const badet::examples::SeedProgress progress(first, last, frames, quiet);
    for (std::uint64_t seed = first; seed <= last; ++seed) {
      const auto scene = badet::sim::make_scene(seed, so);
      (scene.highway ? highway : city) += 1;
      for (int k = 0; k < frames; ++k) {
        progress.frame(seed, k);
        const auto t0 = std::chrono::steady_clock::now();
        const auto frame = badet::sim::render_frame(scene, k);
        render_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        ++rendered;
        const auto dets = detector.detect(scene, frame);
        std::vector<badet::Detection> d;
        d.reserve(dets.size());
        for (const auto& sd : dets) d.push_back(sd.det);
        const auto g = rule.boxes(frame);
        evaluator.add_frame(d, g);
      }
      progress.sequence_done(seed);
      if (seed == last) break;
    }
    progress.done();
    const auto r = evaluator.result();
    const double ms = 1e3 * render_seconds / static_cast<double>(rendered);
    std::printf("simulated benchmark: seeds %llu-%llu (%d city, %d highway), %d frames each, %ld frames\n",
                static_cast<unsigned long long>(first), static_cast<unsigned long long>(last), city, highway, frames,
                rendered);
    std::printf("%s per frame: %.1f ms (%dx%d, single thread)\n", no_render ? "ray cast (no shading)" : "render",
                ms, so.width, so.height);
    std::printf("first stage (SimulatedMonocularDetector), AP / APH in %%, KITTI 40-point rule\n");
    std::printf("%-11s %7s %7s %7s %7s %7s | %6s %7s %6s %7s %7s %6s\n", "band", "num_gt", "AP70", "APH70", "AP50",
                "APH50", "n_pose", "|dz| m", "|dz|/z", "|dx| m", "|dyaw|", "flip");
    std::vector<const badet::eval::BandResult*> rows;
    for (const auto& b : r.bands) rows.push_back(&b);
    rows.push_back(&r.overall);
    for (const auto* b : rows) {
      const auto& p = b->pose;
      std::printf("%-11s %7d %7.2f %7.2f %7.2f %7.2f | %6d %7.2f %6.3f %7.2f %7.3f %6.3f\n",
                  badet::examples::band_label(*b).c_str(), b->num_gt,
                  100 * b->ap[0], 100 * b->aph[0], 100 * b->ap[1], 100 * b->aph[1], p.count, p.depth_abs_mean,
                  p.depth_rel_mean, p.lateral_abs_mean, p.yaw_abs_mean, p.flip_rate);
    }
    if (!json_path.empty()) {
      nlohmann::json j{{"seeds", {first, last}},        {"frames", frames},
                       {"city", city},                  {"highway", highway},
                       {"ms_per_frame", ms},            {"rendered", !no_render},
                       {"iou_thresholds", r.iou_thresholds}, {"num_detections", r.num_detections}};
      j["bands"] = nlohmann::json::array();
      for (const auto& b : r.bands) j["bands"].push_back(badet::examples::to_json(b));
      j["overall"] = badet::examples::to_json(r.overall);
      std::ofstream(json_path) << j.dump(2) << "\n";
    }
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
