// Tracker::update over frames of arbitrary boxes and scores: reported tracks with valid boxes
// and unique ids per frame, or std::invalid_argument for a bad box or score.
#include <algorithm>
#include <set>
#include <stdexcept>
#include <vector>

#include "badet/tracking/tracker.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzedDataProvider in(data, size);
  // badet's default or AB3DMOT v1's rules (gate after the assignment, reports of unmatched tracks).
  badet::tracking::TrackerOptions o =
      in.ConsumeBool() ? badet::tracking::ab3dmot_v1_options() : badet::tracking::TrackerOptions{};
  o.min_hits = in.ConsumeIntegralInRange<int>(1, 3);
  o.max_age = in.ConsumeIntegralInRange<int>(1, 5);
  o.report_unmatched_frames = std::min(o.report_unmatched_frames, o.max_age - 1);
  o.metric = in.ConsumeBool() ? badet::tracking::AssociationMetric::giou_3d : badet::tracking::AssociationMetric::iou_3d;
  o.threshold = o.metric == badet::tracking::AssociationMetric::giou_3d ? -0.5 : 0.01;
  o.gate_after_assignment = o.gate_after_assignment && o.metric == badet::tracking::AssociationMetric::iou_3d;
  badet::tracking::Tracker<double> tracker(o);
  using badet::fuzz::expect;
  const int frames = in.ConsumeIntegralInRange<int>(1, 12);
  for (int f = 0; f < frames && in.remaining_bytes() > 0; ++f) {
    const int n = in.ConsumeIntegralInRange<int>(0, 8);
    std::vector<badet::Box3D<double>> boxes;
    std::vector<double> scores;
    for (int k = 0; k < n; ++k) {
      boxes.push_back(badet::fuzz::box(in));
      scores.push_back(badet::fuzz::number(in, -2, 16));
    }
    try {
      const auto out = tracker.update(boxes, scores);
      std::set<int> ids;
      for (const auto& t : out) {
        expect(t.box.is_valid(), "reported boxes are valid");
        expect(ids.insert(t.id).second, "ids unique within a frame");
        expect(t.detection >= -1 && t.detection < n, "detection index in range");
      }
    } catch (const std::invalid_argument&) {
      return 0;  // the tracker's state after a rejected frame is not specified
    }
  }
  return 0;
}
