// Uses the opt-in badet::ceres component from an installed badet.
#include <badet/ceres/manifold.hpp>

int main() {
  const badet::ceres_backend::SE3Manifold manifold;
  double x[7] = {0, 0, 0, 1, 1, 2, 3}, d[6] = {0.1, 0, 0, 0, 0, 0.2}, y[7], back[6];
  manifold.Plus(x, d, y);
  manifold.Minus(y, x, back);
  return std::abs(back[0] - 0.1) < 1e-12 && std::abs(back[5] - 0.2) < 1e-12 ? 0 : 1;
}
