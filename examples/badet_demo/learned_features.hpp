// badet_demo's learned RoI features (--features learned): the TorchScript extractor of
// badet.learned through badet::torch_backend::TorchRoiFeatures, behind a type-erased function so
// that badet_demo.cpp compiles the same with and without libtorch. learned_features_torch.cpp
// implements it when CMake finds Torch, learned_features_none.cpp (an error) when it does not.
#pragma once

#include <functional>
#include <span>
#include <string>
#include <vector>

#include "badet/pipeline/detector.hpp"

namespace badet::examples {

using RoiFeatureFunction =
    std::function<void(const PipelineFrame&, std::span<const Box2D<double>>, std::vector<RoiFeatures>&)>;

/// Whether this badet_demo was built with libtorch.
bool learned_features_available();

/// The extractor at `file` (empty: the committed python/badet/data/roi_features.torchscript.pt) on
/// one intra-op thread; throws std::invalid_argument when it cannot be loaded or libtorch is absent.
RoiFeatureFunction learned_roi_features(const std::string& file);

}  // namespace badet::examples
