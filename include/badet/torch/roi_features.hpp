// Learned RoI features from C++: the TorchScript feature extractor that badet.learned trains and
// exports (python/examples/train_roi_features.py), run through libtorch. An opt-in backend
// (target badet::torch, found when CMake finds Torch), like badet::ceres.
//
// The extractor is one module, `forward(image (H, W) float32, boxes (M, 4) float64) ->
// (features (M, C, rows, cols) float32, clipped boxes (M, 4) float64)` on the grid it was trained
// for, and `features_on_grid(image, boxes, rows, cols)` on another: the boxes clipped as
// badet::clip_roi_box, resampled from a box-filter pyramid, standardised and passed through the
// network (python/badet/learned.py). The Python path and this one run the same module, so their
// features agree to rounding (python/tests/test_learned.py checks 1e-5).
//
// `TorchRoiFeatures` loads a module file and computes the RoiFeatures of a frame's boxes;
// `LearnedDetector` binds the Detector concept with a box source (as ReferenceDetector) and these
// features. Libtorch's intra-op thread count is the process's (at::set_num_threads).
#pragma once

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include <ATen/Parallel.h>
#include <torch/script.h>

#include "badet/common/error.hpp"
#include "badet/common/image.hpp"
#include "badet/features/roi.hpp"
#include "badet/pipeline/detector.hpp"
#include "badet/pipeline/reference_detector.hpp"

namespace badet::torch_backend {

class TorchRoiFeatures {
 public:
  /// Loads the TorchScript extractor at `file`; throws std::invalid_argument naming the file when
  /// it cannot be read or is not such an extractor (no positive integer rows, cols, channels).
  explicit TorchRoiFeatures(const std::filesystem::path& file) {
    constexpr std::string_view where = "TorchRoiFeatures";
    try {
      module_ = ::torch::jit::load(file.string(), ::torch::kCPU);
      rows_ = static_cast<int>(module_.attr("rows").toInt());
      cols_ = static_cast<int>(module_.attr("cols").toInt());
      channels_ = static_cast<int>(module_.attr("channels").toInt());
      has_grid_method_ = module_.find_method("features_on_grid").has_value();
    } catch (const c10::Error& e) {
      detail::require(false, where, "cannot load a RoI feature extractor from " + file.string() + ": " + e.msg());
    }
    detail::require(rows_ > 0 && cols_ > 0 && channels_ > 0, where,
                    file.string() + ": rows, cols and channels must be positive");
    module_.eval();
  }

  int rows() const { return rows_; }
  int cols() const { return cols_; }
  int channels() const { return channels_; }
  /// Whether the module computes features on grids other than rows() x cols().
  bool any_grid() const { return has_grid_method_; }

  /// One RoiFeatures per box of `image` (grey values, finite): the grid on the clipped box and
  /// rows * cols rows of `channels()` features (cell (r, c) at row r * cols + c), on the module's
  /// rows() x cols() grid, or on `rows` x `cols` when both are positive. Throws
  /// std::invalid_argument for an empty image, non-finite pixels or boxes, a negative or a lone
  /// grid size, another grid from a module without features_on_grid, or a module whose output
  /// does not have the shapes above.
  void compute(const ImageF& image, std::span<const Box2D<double>> boxes, std::vector<RoiFeatures>& out,
               int rows = 0, int cols = 0) {
    constexpr std::string_view where = "TorchRoiFeatures::compute";
    detail::require(rows >= 0 && cols >= 0 && (rows > 0) == (cols > 0), where,
                    "rows and cols must be both positive (a grid) or both 0 (the module's grid)");
    const bool own_grid = rows == 0 || (rows == rows_ && cols == cols_);
    if (rows == 0) {
      rows = rows_;
      cols = cols_;
    }
    detail::require(own_grid || has_grid_method_, where,
                    "the module has no features_on_grid method: it computes its own grid only (export it again)");
    detail::require(image.rows() >= 2 && image.cols() >= 2, where, "image must be at least 2 x 2 pixels");
    detail::require(image.allFinite(), where, "image has non-finite pixels");
    const auto n = static_cast<std::int64_t>(boxes.size());
    out.resize(boxes.size());
    if (n == 0) return;
    boxes_.resize(boxes.size() * 4);
    for (std::size_t k = 0; k < boxes.size(); ++k) {
      const Box2D<double>& b = boxes[k];
      detail::require(std::isfinite(b.x1) && std::isfinite(b.y1) && std::isfinite(b.x2) && std::isfinite(b.y2), where,
                      "boxes[" + std::to_string(k) + "] is not finite");
      boxes_[4 * k] = b.x1;
      boxes_[4 * k + 1] = b.y1;
      boxes_[4 * k + 2] = b.x2;
      boxes_[4 * k + 3] = b.y2;
    }
    // ImageF is row-major and contiguous: the tensor views its pixels without a copy.
    const auto image_t = ::torch::from_blob(const_cast<float*>(image.data()), {image.rows(), image.cols()},
                                            ::torch::TensorOptions().dtype(::torch::kFloat32));
    const auto boxes_t = ::torch::from_blob(boxes_.data(), {n, 4}, ::torch::TensorOptions().dtype(::torch::kFloat64));
    ::torch::Tensor features_t, clipped_t;
    try {
      ::torch::NoGradGuard no_grad;
      const auto result = own_grid ? module_.forward({image_t, boxes_t}).toTuple()
                                   : module_.get_method("features_on_grid")({image_t, boxes_t, rows, cols}).toTuple();
      detail::require(result->elements().size() == 2, where, "the module must return (features, boxes)");
      features_t = result->elements()[0].toTensor().contiguous();
      clipped_t = result->elements()[1].toTensor().to(::torch::kFloat64).contiguous();
    } catch (const c10::Error& e) {
      detail::require(false, where, std::string("the module failed: ") + e.msg());
    }
    detail::require(features_t.scalar_type() == ::torch::kFloat32 && features_t.dim() == 4 && features_t.size(0) == n &&
                        features_t.size(1) == channels_ && features_t.size(2) == rows && features_t.size(3) == cols,
                    where, "the module's features must be (M, channels, rows, cols) float32");
    detail::require(clipped_t.dim() == 2 && clipped_t.size(0) == n && clipped_t.size(1) == 4, where,
                    "the module's boxes must be (M, 4)");
    const float* f = features_t.data_ptr<float>();
    const double* c = clipped_t.data_ptr<double>();
    const Eigen::Index cells = static_cast<Eigen::Index>(rows) * cols;
    for (std::size_t k = 0; k < boxes.size(); ++k) {
      out[k].grid = features::RoiGrid(Box2D<double>{c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]}, rows, cols);
      // The module's (C, rows, cols) block of box k is the transpose of the (cells, C) rows.
      out[k].features = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
                            f + static_cast<Eigen::Index>(k) * channels_ * cells, channels_, cells)
                            .transpose();
    }
  }

 private:
  ::torch::jit::script::Module module_;
  int rows_{0}, cols_{0}, channels_{0};
  bool has_grid_method_{false};
  std::vector<double> boxes_;  ///< the boxes as the module's (M, 4) input
};

/// A Detector (pipeline/detector.hpp): the boxes of `source` (as ReferenceDetector) and the
/// learned RoI features of `extractor`.
template <BoxSource Source>
class LearnedDetector {
 public:
  LearnedDetector(Source source, TorchRoiFeatures extractor)
      : source_(std::move(source)), extractor_(std::move(extractor)) {}

  FrameDetections detect(const PipelineFrame& frame) { return source_(frame); }

  void roi_features(const PipelineFrame& frame, std::span<const Box2D<double>> boxes, std::vector<RoiFeatures>& out) {
    detail::require(frame.image != nullptr, "LearnedDetector::roi_features",
                    "frame.image is needed: the network computes its features from pixels");
    extractor_.compute(*frame.image, boxes, out);
  }

 private:
  Source source_;
  TorchRoiFeatures extractor_;
};

}  // namespace badet::torch_backend
