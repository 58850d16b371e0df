// Pipeline::push and finish on frames whose detections and RoI features come from arbitrary
// numbers: output boxes that are valid and in range, or std::invalid_argument naming the bad
// input (a bad box or score, a feature map of the wrong shape, NaN features).
#include <stdexcept>
#include <vector>

#include "badet/pipeline/pipeline.hpp"
#include "fuzz_common.hpp"

namespace {

struct FuzzedDetector {
  FuzzedDataProvider* in;

  badet::FrameDetections detect(const badet::PipelineFrame&) {
    badet::FrameDetections out;
    const int n = in->ConsumeIntegralInRange<int>(0, 5);
    for (int k = 0; k < n; ++k) {
      badet::Detection d;
      d.score = badet::fuzz::number(*in, 0, 1);
      d.box3d = badet::fuzz::box(*in);
      const double x1 = badet::fuzz::number(*in, 0, 1200), y1 = badet::fuzz::number(*in, 0, 350);
      d.box2d = {x1, y1, x1 + badet::fuzz::number(*in, 0, 300), y1 + badet::fuzz::number(*in, 0, 200)};
      out.push_back(d);
    }
    return out;
  }

  void roi_features(const badet::PipelineFrame&, std::span<const badet::Box2D<double>> boxes,
                    std::vector<badet::RoiFeatures>& out) {
    // Usually one map per box of the right shape; sometimes one too many or too few.
    const int extra = in->ConsumeIntegralInRange<int>(0, 15) == 0 ? in->ConsumeIntegralInRange<int>(-1, 1) : 0;
    out.resize(static_cast<std::size_t>(std::max<int>(0, static_cast<int>(boxes.size()) + extra)));
    for (std::size_t k = 0; k < out.size(); ++k) {
      const int rows = in->ConsumeIntegralInRange<int>(1, 4), cols = in->ConsumeIntegralInRange<int>(1, 4);
      out[k].grid = badet::features::RoiGrid(boxes.empty() ? badet::Box2D<double>{0, 0, 1, 1} : boxes[std::min(k, boxes.size() - 1)],
                                             rows, cols);
      const int channels = in->ConsumeIntegralInRange<int>(1, 4);
      const int cells = in->ConsumeIntegralInRange<int>(0, 15) == 0 ? rows * cols + 1 : rows * cols;
      out[k].features.resize(cells, channels);
      for (int i = 0; i < cells; ++i) {
        for (int c = 0; c < channels; ++c) out[k].features(i, c) = static_cast<float>(badet::fuzz::number(*in, -1, 1));
      }
    }
  }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzedDataProvider in(data, size);
  FuzzedDetector detector{&in};
  badet::PipelineOptions o;
  o.online = in.ConsumeBool();
  const badet::PinholeCamera<double> camera(721.5, 721.5, 609.6, 172.9);
  using badet::fuzz::expect;
  try {
    badet::Pipeline<FuzzedDetector> pipeline(detector, camera, o);
    const int frames = in.ConsumeIntegralInRange<int>(1, 8);
    for (int f = 0; f < frames; ++f) {
      badet::PipelineFrame frame;
      frame.index = f;
      for (const auto& b : pipeline.push(frame)) expect(b.box.is_valid(), "online boxes are valid");
    }
    const auto result = pipeline.finish();
    for (const auto& stage : result.stages) {
      expect(static_cast<int>(stage.size()) == frames, "one entry per frame in every stage");
      for (const auto& boxes : stage) {
        for (const auto& b : boxes) expect(b.box.is_valid() && b.frame >= 0 && b.frame < frames, "output boxes valid");
      }
    }
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
