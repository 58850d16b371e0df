#include "feature_source.hpp"

#include "badet/common/error.hpp"

namespace badet::examples {

bool learned_features_available() { return false; }

RoiFeatureFunction learned_roi_features(const std::string&) {
  detail::require(false, "--features learned",
                  "this program was built without libtorch (install Debian's libtorch-dev and reconfigure with GCC)");
  return {};
}

}  // namespace badet::examples
