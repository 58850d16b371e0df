// The OBA problem of badet/oba/solver.hpp built in Ceres 2.1 (autodiff cost functions, the
// keypoints eliminated, one thread; DENSE_SCHUR, or ITERATIVE_SCHUR with SCHUR_JACOBI and the same
// eta when the options ask for schur_pcg), for the cost and speed comparisons of
// tests/test_oba_ceres.cpp and benchmarks/bench_oba_ceres.cpp. Yaw-only poses; the same
// residuals, weights, loss, start and tolerances as the native solver; a problem switched to its
// featuremetric residuals (oba::ObaSolver::prepare_featuremetric) gets them as dynamic-size
// autodiff cost functions through the same sampler (common/feature_grid.hpp).
#pragma once

#include <cmath>
#include <memory>
#include <vector>

#include <ceres/ceres.h>

#include <Eigen/Core>

#include "badet/ceres/solver.hpp"
#include "badet/common/error.hpp"
#include "badet/common/feature_grid.hpp"
#include "badet/oba/options.hpp"
#include "badet/oba/problem.hpp"

namespace badet {

/// Ceres's dual numbers as badet scalars, so that badet's templated residuals (the priors of
/// oba/problem.hpp, heading_difference) take them as they take badet::Jet.
template <int N>
struct ScalarTraits<ceres::Jet<double, N>> {
  using Real = double;
  static double value(const ceres::Jet<double, N>& x) { return x.a; }
};

}  // namespace badet

namespace badet::ceres_backend {

namespace oba_detail {

/// The pixel of object point P under the yaw-only pose (x, y, z, yaw): project(K, R_y(yaw) P + t);
/// false when it is not in front of min_depth.
template <class T>
bool project_yaw_pose(const T* pose, const T* P, double fx, double fy, double cx, double cy, double min_depth, T& u, T& v) {
  using std::cos;
  using std::sin;
  const T c = cos(pose[3]), s = sin(pose[3]);
  const T X = c * P[0] + s * P[2] + pose[0];
  const T Y = P[1] + pose[1];
  const T Z = -s * P[0] + c * P[2] + pose[2];
  if (!(scalar_value(Z) > min_depth)) return false;
  u = T(fx) * X / Z + T(cx);
  v = T(fy) * Y / Z + T(cy);
  return true;
}

/// Paper Eq. 7: w (px - project(K, R_y(yaw) P + t)); pose (x, y, z, yaw), point (3).
struct Reprojection {
  double fx, fy, cx, cy, u, v, w, min_depth;
  template <class T>
  bool operator()(const T* pose, const T* P, T* r) const {
    T pu, pv;
    if (!project_yaw_pose(pose, P, fx, fy, cx, cy, min_depth, pu, pv)) return false;
    r[0] = T(w) * (T(u) - pu);
    r[1] = T(w) * (T(v) - pv);
    return true;
  }
};

/// Paper Eq. 9: w_f (f_i - F_t(project(K, R_y(yaw) P + t))), C residuals; parameters pose (4),
/// point (3). The grid and the reference belong to the problem.
struct Featuremetric {
  const FeatureGridView* grid;
  const float* reference;
  double fx, fy, cx, cy, w, min_depth;
  template <class T>
  bool operator()(T const* const* parameters, T* r) const {
    T u, v;
    if (!project_yaw_pose(parameters[0], parameters[1], fx, fy, cx, cy, min_depth, u, v)) return false;
    if (!sample_features(*grid, u, v, r)) return false;
    for (int k = 0; k < grid->channels; ++k) r[k] = T(w) * (T(static_cast<double>(reference[k])) - r[k]);
    return true;
  }
};

/// The first-stage pose prior (oba::FramePrior): w_c .* (t - c_det), w_yaw wrap(yaw - yaw_det).
struct PosePrior {
  oba::FramePrior p;
  template <class T>
  bool operator()(const T* pose, T* r) const {
    const Eigen::Matrix<T, 3, 1> rc = p.center_residual(Eigen::Matrix<T, 3, 1>(pose[0], pose[1], pose[2]));
    for (int k = 0; k < 3; ++k) r[k] = rc[k];
    r[3] = p.yaw_residual(pose[3]);
    return true;
  }
};

/// The first-stage size prior (oba::FramePrior): w_s .* (s - s_det).
struct SizePrior {
  oba::FramePrior p;
  template <class T>
  bool operator()(const T* s, T* r) const {
    if (!(scalar_value(s[0]) > 0 && scalar_value(s[1]) > 0 && scalar_value(s[2]) > 0)) return false;
    const Eigen::Matrix<T, 3, 1> rs = p.size_residual(Eigen::Matrix<T, 3, 1>(s[0], s[1], s[2]));
    for (int k = 0; k < 3; ++k) r[k] = rs[k];
    return true;
  }
};

/// w_v (a c_w[t-1] + b c_w[t] + c c_w[t+1]), (a, b, c) = coeff.
struct Velocity {
  Eigen::Matrix3d R[3];
  Eigen::Vector3d t[3];
  Eigen::Vector3d coeff{1, -2, 1};
  double w;
  template <class T>
  bool operator()(const T* a, const T* b, const T* c, T* r) const {
    const T* p[3] = {a, b, c};
    for (int k = 0; k < 3; ++k) r[k] = T(0);
    for (int j = 0; j < 3; ++j) {
      const double f = coeff[j];
      for (int k = 0; k < 3; ++k) {
        r[k] += T(f * w) * (T(R[j](k, 0)) * p[j][0] + T(R[j](k, 1)) * p[j][1] + T(R[j](k, 2)) * p[j][2] + T(t[j][k]));
      }
    }
    return true;
  }
};

/// w_w (a wrap(psi_a - psi_b) + c wrap(psi_c - psi_b)), psi = yaw + world yaw, (a, b, c) = coeff.
struct YawRate {
  double world_yaw[3];
  Eigen::Vector3d coeff{1, -2, 1};
  double w;
  template <class T>
  bool operator()(const T* a, const T* b, const T* c, T* r) const {
    const T psi_b = b[3] + T(world_yaw[1]);
    r[0] = T(w) * (T(coeff[0]) * heading_difference(T(a[3] + T(world_yaw[0])), psi_b) +
                   T(coeff[2]) * heading_difference(T(c[3] + T(world_yaw[2])), psi_b));
    return true;
  }
};

/// w_P (P - P_0), P_0 the prior's centre.
struct PointPrior {
  double w;
  Eigen::Vector3d centre;
  template <class T>
  bool operator()(const T* P, T* r) const {
    for (int k = 0; k < 3; ++k) r[k] = T(w) * (P[k] - T(centre[k]));
    return true;
  }
};

/// w_in max(0, |P_k| - s_k / 2), object axes x, y, z against l, h, w.
struct InsideBox {
  double w;
  template <class T>
  bool operator()(const T* P, const T* s, T* r) const {
    constexpr int axis_size[3] = {0, 2, 1};
    for (int k = 0; k < 3; ++k) {
      const T e = (scalar_value(P[k]) >= 0 ? P[k] : -P[k]) - T(0.5) * s[axis_size[k]];
      r[k] = scalar_value(e) > 0 ? T(w) * e : T(0);
    }
    return true;
  }
};

}  // namespace oba_detail

/// A prepared OBA problem (oba::ObaSolver::prepare) solved by Ceres. The parameter memory is
/// owned here; the start is the problem's.
class CeresOba {
 public:
  CeresOba(const oba::ObaProblem& pb, const oba::ObaOptions& options) {
    badet::detail::require(pb.pose_model == oba::PoseModel::yaw_only, "CeresOba", "only the yaw_only pose model is built");
    using namespace oba_detail;
    const auto T = static_cast<std::size_t>(pb.num_frames);
    poses_.resize(T);
    for (std::size_t t = 0; t < T; ++t) poses_[t] << pb.priors[t].center, pb.priors[t].yaw;
    size_ = pb.size0;
    points_ = pb.points0;
    ceres::Problem::Options po;
    problem_ = std::make_unique<ceres::Problem>(po);
    const solver::Loss loss = pb.loss;
    for (int i = 0; i < pb.num_points(); ++i) {
      for (int j = pb.point_begin[static_cast<std::size_t>(i)]; j < pb.point_begin[static_cast<std::size_t>(i) + 1]; ++j) {
        const auto& o = pb.obs[static_cast<std::size_t>(j)];
        double* pose = poses_[static_cast<std::size_t>(o.frame)].data();
        double* P = points_[static_cast<std::size_t>(i)].data();
        if (pb.featuremetric) {
          auto* f = new ceres::DynamicAutoDiffCostFunction<Featuremetric, 7>(new Featuremetric{
              &pb.feature_grids[static_cast<std::size_t>(o.frame)],
              pb.references.data() + static_cast<std::size_t>(pb.channels) * static_cast<std::size_t>(i), pb.camera.fx,
              pb.camera.fy, pb.camera.cx, pb.camera.cy, pb.w_feature, pb.min_depth});
          f->AddParameterBlock(4);
          f->AddParameterBlock(3);
          f->SetNumResiduals(pb.channels);
          problem_->AddResidualBlock(f, to_ceres(pb.feature_loss), pose, P);
          continue;
        }
        auto* f = new ceres::AutoDiffCostFunction<Reprojection, 2, 4, 3>(new Reprojection{
            pb.camera.fx, pb.camera.fy, pb.camera.cx, pb.camera.cy, o.px.x(), o.px.y(), o.w, pb.min_depth});
        problem_->AddResidualBlock(f, to_ceres(loss), pose, P);
      }
    }
    for (std::size_t t = 0; t < T; ++t) {
      problem_->AddResidualBlock(new ceres::AutoDiffCostFunction<PosePrior, 4, 4>(new PosePrior{pb.priors[t]}), nullptr,
                                 poses_[t].data());
      problem_->AddResidualBlock(
          new ceres::AutoDiffCostFunction<SizePrior, 3, 3>(new SizePrior{pb.priors[t]}), nullptr,
          size_.data());
    }
    if (pb.velocity_prior) {
      for (std::size_t j = 0; j < pb.velocity_coeffs.size(); ++j) {
        const auto f = static_cast<std::size_t>(pb.velocity_first[j]);
        auto* v = new Velocity;
        for (std::size_t k = 0; k < 3; ++k) {
          v->R[k] = pb.T_world_cam[f + k].rotation_matrix();
          v->t[k] = pb.T_world_cam[f + k].translation();
        }
        v->w = pb.w_velocity;
        v->coeff = pb.velocity_coeffs[j];
        problem_->AddResidualBlock(new ceres::AutoDiffCostFunction<Velocity, 3, 4, 4, 4>(v), nullptr, poses_[f].data(),
                                   poses_[f + 1].data(), poses_[f + 2].data());
      }
    }
    if (pb.yaw_rate_prior) {
      for (std::size_t j = 0; j < pb.velocity_coeffs.size(); ++j) {
        const auto f = static_cast<std::size_t>(pb.velocity_first[j]);
        auto* y = new YawRate{{pb.world_yaw[f], pb.world_yaw[f + 1], pb.world_yaw[f + 2]}, pb.velocity_coeffs[j],
                              pb.w_yaw_rate};
        problem_->AddResidualBlock(new ceres::AutoDiffCostFunction<YawRate, 1, 4, 4, 4>(y), nullptr, poses_[f].data(),
                                   poses_[f + 1].data(), poses_[f + 2].data());
      }
    }
    for (int i = 0; i < pb.num_points(); ++i) {
      double* P = points_[static_cast<std::size_t>(i)].data();
      if (pb.w_point > 0) {
        auto* prior = new PointPrior{pb.w_point, pb.point_prior[static_cast<std::size_t>(i)]};
        problem_->AddResidualBlock(new ceres::AutoDiffCostFunction<PointPrior, 3, 3>(prior), nullptr, P);
      }
      if (pb.inside_box) {
        problem_->AddResidualBlock(new ceres::AutoDiffCostFunction<InsideBox, 3, 3, 3>(new InsideBox{pb.w_inside}), nullptr, P,
                                   size_.data());
      }
    }
    options_ = to_ceres(options.solver);  // schur_pcg: eta is linear_model_tolerance, Nash and Sofer's test in both
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (auto& P : points_) ordering->AddElementToGroup(P.data(), 0);
    for (auto& p : poses_) ordering->AddElementToGroup(p.data(), 1);
    ordering->AddElementToGroup(size_.data(), 1);
    options_.linear_solver_ordering = ordering;
  }

  /// Runs Ceres from the problem's start (or from where the last solve ended).
  ceres::Solver::Summary solve() {
    ceres::Solver::Summary summary;
    ceres::Solve(options_, problem_.get(), &summary);
    return summary;
  }

  /// Moves the parameters to a state: (x, y, z, yaw) per frame, the size, one point per problem
  /// point (the next solve() starts there). Throws std::invalid_argument on a state of the wrong shape.
  void set_state(const std::vector<Eigen::Vector4d>& poses, const Eigen::Vector3d& size,
                 const std::vector<Eigen::Vector3d>& points) {
    badet::detail::require(poses.size() == poses_.size() && points.size() == points_.size(), "CeresOba::set_state",
                           "need one pose per frame and one point per problem point");
    // Copied element by element: the problem holds pointers into these vectors.
    for (std::size_t t = 0; t < poses.size(); ++t) poses_[t] = poses[t];
    size_ = size;
    for (std::size_t i = 0; i < points.size(); ++i) points_[i] = points[i];
  }

  ceres::Solver::Options& options() { return options_; }
  const std::vector<Eigen::Vector4d>& poses() const { return poses_; }  ///< (x, y, z, yaw) per frame
  const Eigen::Vector3d& size() const { return size_; }
  const std::vector<Eigen::Vector3d>& points() const { return points_; }

 private:
  std::vector<Eigen::Vector4d> poses_;
  Eigen::Vector3d size_;
  std::vector<Eigen::Vector3d> points_;
  std::unique_ptr<ceres::Problem> problem_;
  ceres::Solver::Options options_;
};

}  // namespace badet::ceres_backend
