// ObaSolver::solve (ObaProblem::assign validates its input) on a tracklet of arbitrary frames and
// keypoint observations: a status, and when refined finite valid boxes, one per frame; or
// std::invalid_argument naming the bad input.
#include <stdexcept>
#include <vector>

#include "badet/oba/solver.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzedDataProvider in(data, size);
  badet::oba::ObaOptions o;
  o.pose_model = in.ConsumeBool() ? badet::oba::PoseModel::yaw_only : badet::oba::PoseModel::se3;
  o.solver.max_iterations = 20;
  const int frames = in.ConsumeIntegralInRange<int>(1, 6);
  std::vector<badet::oba::FrameInput> input(static_cast<std::size_t>(frames));
  const bool times = in.ConsumeBool();
  for (int t = 0; t < frames; ++t) {
    auto& f = input[static_cast<std::size_t>(t)];
    f.detection = badet::fuzz::box(in);
    if (times) f.time = badet::fuzz::number(in, t, t + 1);
    if (in.ConsumeIntegralInRange<int>(0, 3) == 0) {
      Eigen::Matrix<double, 7, 1> sigma;
      for (int k = 0; k < 7; ++k) sigma[k] = badet::fuzz::number(in, 0, 2);
      f.sigma = sigma;
    }
  }
  const int n = in.ConsumeIntegralInRange<int>(0, 40);
  std::vector<badet::oba::Observation> obs;
  for (int k = 0; k < n; ++k) {
    badet::oba::Observation ob;
    ob.frame = in.ConsumeIntegralInRange<int>(-1, frames);
    ob.keypoint = in.ConsumeIntegralInRange<int>(-1, 12);
    ob.px.x() = badet::fuzz::number(in, 0, 1242);
    ob.px.y() = badet::fuzz::number(in, 0, 375);
    ob.weight = in.ConsumeBool() ? 1.0 : badet::fuzz::number(in, 0, 4);
    obs.push_back(ob);
  }
  const badet::PinholeCamera<double> camera(721.5, 721.5, 609.6, 172.9);
  try {
    badet::oba::ObaSolver solver(o);
    const auto r = solver.solve(input, obs, camera);
    using badet::fuzz::expect;
    if (r.refined) {
      expect(r.boxes.size() == input.size(), "one box per frame");
      for (const auto& b : r.boxes) expect(b.is_valid(), "refined boxes are valid");
    }
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
