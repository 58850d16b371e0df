// The learned RoI features through libtorch (badet::torch_backend): the committed TorchScript
// extractor loads, gives one (rows * cols) x C block per box on the clipped box, does not depend on
// which other boxes share the call, and bad input gives clear errors. The features equal the
// Python path's to 1e-5 (python/tests/test_learned.py runs examples/learned_features_torch).
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"
#include "badet/torch/roi_features.hpp"

namespace {

using badet::torch_backend::TorchRoiFeatures;

struct SimFrame {
  badet::sim::Frame frame;
  std::vector<badet::Box2D<double>> boxes;
};

SimFrame sim_frame() {
  badet::sim::SequenceOptions so;
  so.num_frames = 40;
  const auto scene = badet::sim::make_scene(0, so);
  SimFrame s{badet::sim::render_frame(scene, 30), {}};
  for (const auto& d : badet::sim::SimulatedMonocularDetector().detect(scene, s.frame)) s.boxes.push_back(d.det.box2d);
  s.boxes.push_back({-40.0, -10.0, 30.0, 50.0});  // partly outside the image: clipped
  return s;
}

}  // namespace

TEST_CASE("the committed extractor gives a block of features per box on the clipped box") {
  TorchRoiFeatures extractor(BADET_EXTRACTOR_FILE);
  CHECK(extractor.rows() == 12);
  CHECK(extractor.cols() == 16);
  CHECK(extractor.channels() > 0);
  const auto s = sim_frame();
  REQUIRE(s.boxes.size() >= 3);
  std::vector<badet::RoiFeatures> all;
  extractor.compute(s.frame.image, s.boxes, all);
  REQUIRE(all.size() == s.boxes.size());
  const double w = static_cast<double>(s.frame.image.cols()), h = static_cast<double>(s.frame.image.rows());
  for (std::size_t k = 0; k < all.size(); ++k) {
    const auto clipped = badet::clip_roi_box(s.boxes[k], w, h);
    CHECK(all[k].grid.box.x1 == clipped.x1);
    CHECK(all[k].grid.box.y1 == clipped.y1);
    CHECK(all[k].grid.box.x2 == clipped.x2);
    CHECK(all[k].grid.box.y2 == clipped.y2);
    CHECK(all[k].grid.rows == 12);
    CHECK(all[k].grid.cols == 16);
    REQUIRE(all[k].features.rows() == 12 * 16);
    REQUIRE(all[k].features.cols() == extractor.channels());
    CHECK(all[k].features.allFinite());
    // Cells differ from each other: the features depend on the pixels.
    CHECK((all[k].features.rowwise() - all[k].features.row(0)).norm() > 1e-3);
  }
  // Each box alone gives its block of the batched call.
  for (std::size_t k = 0; k < s.boxes.size(); ++k) {
    std::vector<badet::RoiFeatures> one;
    extractor.compute(s.frame.image, std::span(&s.boxes[k], 1), one);
    REQUIRE(one.size() == 1);
    CHECK((one[0].features - all[k].features).cwiseAbs().maxCoeff() <= 1e-5f);
  }
  std::vector<badet::RoiFeatures> none(3);
  extractor.compute(s.frame.image, {}, none);
  CHECK(none.empty());
  // Another grid (features_on_grid): the same boxes, rows * cols cells each; the module's own
  // grid asked for explicitly is the default call.
  REQUIRE(extractor.any_grid());
  std::vector<badet::RoiFeatures> fine, own;
  extractor.compute(s.frame.image, s.boxes, fine, 30, 7);
  extractor.compute(s.frame.image, s.boxes, own, 12, 16);
  REQUIRE(fine.size() == s.boxes.size());
  for (std::size_t k = 0; k < fine.size(); ++k) {
    CHECK(fine[k].grid.rows == 30);
    CHECK(fine[k].grid.cols == 7);
    CHECK(fine[k].grid.box.x1 == all[k].grid.box.x1);
    REQUIRE(fine[k].features.rows() == 30 * 7);
    CHECK(fine[k].features.allFinite());
    CHECK(own[k].features == all[k].features);
  }
}

TEST_CASE("bad input and unloadable files give clear errors") {
  const auto missing = std::filesystem::temp_directory_path() / "badet_missing_extractor.pt";
  std::filesystem::remove(missing);
  auto message_of = [](auto&& f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  CHECK(message_of([&] { TorchRoiFeatures x(missing); }).find("badet_missing_extractor.pt") != std::string::npos);
  const auto junk = std::filesystem::temp_directory_path() / "badet_junk_extractor.pt";
  std::ofstream(junk) << "not a model";
  CHECK(message_of([&] { TorchRoiFeatures x(junk); }).find("cannot load") != std::string::npos);
  std::filesystem::remove(junk);

  TorchRoiFeatures extractor(BADET_EXTRACTOR_FILE);
  std::vector<badet::RoiFeatures> out;
  const std::vector<badet::Box2D<double>> boxes{{10.0, 10.0, 50.0, 40.0}};
  badet::ImageF image = badet::ImageF::Constant(60, 80, 0.5f);
  CHECK(message_of([&] { extractor.compute(badet::ImageF(1, 1), boxes, out); }).find("2 x 2") != std::string::npos);
  image(3, 4) = std::numeric_limits<float>::quiet_NaN();
  CHECK(message_of([&] { extractor.compute(image, boxes, out); }).find("non-finite") != std::string::npos);
  image(3, 4) = 0.5f;
  const std::vector<badet::Box2D<double>> bad{{10.0, 10.0, std::numeric_limits<double>::infinity(), 40.0}};
  CHECK(message_of([&] { extractor.compute(image, bad, out); }).find("boxes[0]") != std::string::npos);
  extractor.compute(image, boxes, out);  // a flat image is valid input
  CHECK(out.at(0).features.allFinite());
  CHECK(message_of([&] { extractor.compute(image, boxes, out, 5, 0); }).find("both positive") != std::string::npos);
  CHECK(message_of([&] { extractor.compute(image, boxes, out, -1, -1); }).find("both positive") != std::string::npos);

  auto source = [](const badet::PipelineFrame&) { return badet::FrameDetections{}; };
  badet::torch_backend::LearnedDetector detector(source, TorchRoiFeatures(BADET_EXTRACTOR_FILE));
  CHECK(message_of([&] { detector.roi_features(badet::PipelineFrame{}, boxes, out); }).find("frame.image") !=
        std::string::npos);
}
