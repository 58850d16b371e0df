#include "feature_source.hpp"

#include <memory>

#include "badet/torch/roi_features.hpp"

namespace badet::examples {

bool learned_features_available() { return true; }

RoiFeatureFunction learned_roi_features(const std::string& file) {
  // One intra-op thread: the examples' timings report one core's time.
  at::set_num_threads(1);
  auto extractor = std::make_shared<torch_backend::TorchRoiFeatures>(file.empty() ? BADET_EXTRACTOR_FILE : file);
  return [extractor](const ImageF& image, std::span<const Box2D<double>> boxes, std::vector<RoiFeatures>& out,
                     int rows, int cols) { extractor->compute(image, boxes, out, rows, cols); };
}

}  // namespace badet::examples
