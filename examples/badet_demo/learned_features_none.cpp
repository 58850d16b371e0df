#include "learned_features.hpp"

#include "badet/common/error.hpp"

namespace badet::examples {

bool learned_features_available() { return false; }

RoiFeatureFunction learned_roi_features(const std::string&) {
  detail::require(false, "badet_demo --features learned",
                  "this badet_demo was built without libtorch (install Debian's libtorch-dev and reconfigure)");
  return {};
}

}  // namespace badet::examples
