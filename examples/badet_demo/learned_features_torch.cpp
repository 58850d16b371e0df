#include "learned_features.hpp"

#include <memory>

#include "badet/torch/roi_features.hpp"

namespace badet::examples {

bool learned_features_available() { return true; }

RoiFeatureFunction learned_roi_features(const std::string& file) {
  // One intra-op thread: the demo's timing table reports one core's time.
  at::set_num_threads(1);
  auto extractor = std::make_shared<torch_backend::TorchRoiFeatures>(file.empty() ? BADET_EXTRACTOR_FILE : file);
  return [extractor](const PipelineFrame& frame, std::span<const Box2D<double>> boxes, std::vector<RoiFeatures>& out) {
    detail::require(frame.image != nullptr, "learned_roi_features", "frame.image is needed");
    extractor->compute(*frame.image, boxes, out);
  };
}

}  // namespace badet::examples
