// The learned RoI features of the examples (badet_demo --features learned, kitti_frames_match
// --features learned): the TorchScript extractor of badet.learned through
// badet::torch_backend::TorchRoiFeatures, behind a type-erased function so that the examples
// compile the same with and without libtorch. feature_source_torch.cpp implements it when CMake
// builds badet::torch, feature_source_none.cpp (an error) when it does not.
#pragma once

#include <functional>
#include <span>
#include <string>
#include <vector>

#include "badet/common/image.hpp"
#include "badet/pipeline/detector.hpp"

namespace badet::examples {

/// The RoI features of `boxes` in `image`, on a `rows` x `cols` grid per box (0 x 0: the
/// extractor's own grid), into `out` (TorchRoiFeatures::compute).
using RoiFeatureFunction =
    std::function<void(const ImageF& image, std::span<const Box2D<double>> boxes, std::vector<RoiFeatures>& out,
                       int rows, int cols)>;

/// Whether the examples were built with libtorch.
bool learned_features_available();

/// The extractor at `file` (empty: the committed python/badet/data/roi_features.torchscript.pt) on
/// one intra-op thread; throws std::invalid_argument when it cannot be loaded or libtorch is absent.
RoiFeatureFunction learned_roi_features(const std::string& file);

}  // namespace badet::examples
