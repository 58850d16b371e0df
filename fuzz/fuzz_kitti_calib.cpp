// read_kitti_p2 and parse_kitti_projection on arbitrary bytes: a camera whose intrinsics and
// offset are finite (so that projecting through it is defined), or std::invalid_argument.
#include <stdexcept>
#include <string_view>

#include "badet/eval/kitti_io.hpp"
#include "fuzz_common.hpp"

namespace {
void check(const badet::KittiProjection& p) {
  badet::fuzz::expect(std::isnormal(p.camera.fx) && p.camera.fx > 0 && std::isnormal(p.camera.fy) && p.camera.fy > 0,
                      "positive normal focal lengths");
  badet::fuzz::expect(std::isfinite(p.camera.cx) && std::isfinite(p.camera.cy) && p.t_cam_rect.allFinite(),
                      "finite principal point and offset");
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    check(badet::parse_kitti_projection(std::string_view(reinterpret_cast<const char*>(data), size)));
  } catch (const std::invalid_argument&) {
  }
  const auto file = badet::fuzz::as_file(data, size, "calib.txt");
  try {
    check(badet::eval::read_kitti_p2(file));
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
