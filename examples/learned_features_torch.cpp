// The learned RoI features of one simulated frame through libtorch (badet::torch_backend): renders
// frame `--frame` of sequence `--seed`, takes the simulated detector's 2D boxes, runs the
// TorchScript extractor on them and writes the clipped boxes and the features as JSON
// (python/tests/test_learned.py compares them with the Python path's to 1e-5). Also prints the
// time per call of the extractor (after two untimed calls) and of the classical dense descriptor on
// the same boxes, each the median of --repeat calls on one intra-op thread.
// ctest: --seed 0 --frame 30 --repeat 3
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "example_common.hpp"
#include "badet/features/descriptor.hpp"
#include "badet/pipeline/reference_detector.hpp"
#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"
#include "badet/torch/roi_features.hpp"

int main(int argc, char** argv) {
  CLI::App app{"learned_features_torch: the TorchScript RoI feature extractor on one simulated frame"};
  std::uint64_t seed = 0;
  int frame = 30, frames = 150, repeat = 5, rows = 0, cols = 0;
  std::string extractor_file = BADET_EXTRACTOR_FILE, json_path;
  app.add_option("--seed", seed, "simulated sequence");
  app.add_option("--frame", frame, "frame of the sequence")->check(CLI::Range(0, 100000));
  app.add_option("--frames", frames, "frames of the sequence (its scene depends on them)")->check(CLI::Range(1, 100000));
  app.add_option("--extractor", extractor_file, "TorchScript extractor (python/examples/train_roi_features.py)");
  app.add_option("--repeat", repeat, "timed calls of each feature source")->check(CLI::Range(1, 1000));
  app.add_option("--json", json_path, "write the boxes and features here");
  app.add_option("--rows", rows, "learned features' grid rows (0 with --cols 0: the extractor's grid)")
      ->check(CLI::Range(0, 1000));
  app.add_option("--cols", cols, "learned features' grid columns")->check(CLI::Range(0, 1000));
  CLI11_PARSE(app, argc, argv);
  try {
    at::set_num_threads(1);
    badet::sim::SequenceOptions so;
    so.num_frames = std::max(frames, frame + 1);
    const auto scene = badet::sim::make_scene(seed, so);
    const auto rendered = badet::sim::render_frame(scene, frame);
    std::vector<badet::Box2D<double>> boxes;
    for (const auto& d : badet::sim::SimulatedMonocularDetector().detect(scene, rendered)) boxes.push_back(d.det.box2d);
    badet::torch_backend::TorchRoiFeatures extractor(extractor_file);
    std::vector<badet::RoiFeatures> learned;
    // Untimed: TorchScript optimises its graph on the first calls.
    extractor.compute(rendered.image, boxes, learned, rows, cols);
    extractor.compute(rendered.image, boxes, learned, rows, cols);
    using badet::examples::median_ms;
    const double learned_ms = median_ms(repeat, [&] { extractor.compute(rendered.image, boxes, learned, rows, cols); });
    auto source = [](const badet::PipelineFrame&) { return badet::FrameDetections{}; };
    badet::ReferenceDetector reference(source);
    std::vector<badet::RoiFeatures> classical;
    int index = 0;
    const double classical_ms = median_ms(repeat, [&] {
      reference.roi_features(badet::PipelineFrame{index++, &rendered.image, std::nullopt}, boxes, classical);
    });
    std::printf("seed %llu frame %d: %zu boxes; RoI features per frame: learned %.2f ms (%d channels), "
                "classical %.2f ms (%ld channels)\n",
                static_cast<unsigned long long>(seed), frame, boxes.size(), learned_ms, extractor.channels(),
                classical_ms, classical.empty() ? 0L : static_cast<long>(classical[0].features.cols()));
    if (!json_path.empty()) {
      nlohmann::json j;
      j["seed"] = seed;
      j["frame"] = frame;
      for (std::size_t k = 0; k < boxes.size(); ++k) {
        const auto& g = learned[k].grid;
        j["boxes2d"].push_back({boxes[k].x1, boxes[k].y1, boxes[k].x2, boxes[k].y2});
        j["clipped"].push_back({g.box.x1, g.box.y1, g.box.x2, g.box.y2});
        const auto& f = learned[k].features;
        j["features"].push_back(std::vector<float>(f.data(), f.data() + f.size()));  // (rows * cols) x C, row-major
      }
      std::ofstream(json_path) << j.dump();
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
