// iou_bev, iou_3d, giou_3d and pairwise_iou on boxes from arbitrary numbers: for valid boxes a
// value in [0, 1] ([-1, 1] for GIoU), symmetric, 1 for a box with itself, never NaN; otherwise
// std::invalid_argument.
#include <algorithm>
#include <limits>
#include <stdexcept>
#include <vector>

#include "badet/geometry/iou.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzedDataProvider in(data, size);
  const badet::Box3D<double> a = badet::fuzz::box(in), b = badet::fuzz::box(in);
  using badet::fuzz::expect;
  try {
    const double bev = badet::iou_bev(a, b), iou = badet::iou_3d(a, b), giou = badet::giou_3d(a, b);
    expect(a.is_valid() && b.is_valid(), "only valid boxes are accepted");
    expect(bev >= 0 && bev <= 1, "iou_bev in [0, 1]");
    expect(iou >= 0 && iou <= 1, "iou_3d in [0, 1]");
    expect(giou >= -1 && giou <= 1, "giou_3d in [-1, 1]");
    expect(iou <= bev + 1e-9, "iou_3d <= iou_bev");
    expect(giou <= iou + 1e-9, "giou_3d <= iou_3d");
    // Clipping footprints of aspect ratio r is exact to about eps r (relative to the larger side).
    const auto aspect = [](const badet::Box3D<double>& x) { return std::max(x.l, x.w) / std::min(x.l, x.w); };
    const double eps64 = 64 * std::numeric_limits<double>::epsilon();
    const double tol_a = 1e-9 + eps64 * aspect(a), tol_ab = tol_a + eps64 * aspect(b);
    expect(std::abs(badet::iou_3d(b, a) - iou) <= tol_ab, "iou_3d symmetric");
    expect(std::abs(badet::giou_3d(b, a) - giou) <= tol_ab, "giou_3d symmetric");
    expect(badet::iou_3d(a, a) >= 1 - tol_a && badet::giou_3d(a, a) >= 1 - tol_a, "a box overlaps itself fully");
    const std::vector<badet::Box3D<double>> va{a, b}, vb{b};
    const auto m = badet::pairwise_iou<double>(va, vb, badet::IouMetric::giou_3d);
    expect(m(0, 0) == giou, "pairwise_iou equals giou_3d");
  } catch (const std::invalid_argument&) {
    expect(!a.is_valid() || !b.is_valid(), "valid boxes are not rejected");
  }
  return 0;
}
