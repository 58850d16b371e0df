// Images and per-pixel maps as Eigen matrices: rows = image height (v), columns = width (u),
// row-major so that a row is contiguous as in every image file format. Pixel (u, v) has its centre
// at continuous coordinates (u + 0.5, v + 0.5) (see docs/conventions.md).
#pragma once

#include <Eigen/Core>

namespace badet {

/// A grey image with intensities in [0, 1], or any single-channel float map (depth in metres).
using ImageF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// An 8-bit single-channel image.
using ImageU8 = Eigen::Matrix<unsigned char, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

}  // namespace badet
