// SO3/SE3 operations with and without Jacobians, beside the same operation in Eigen's geometry
// module and Ceres's rotation.h (the peers), on the same 1024 random elements per iteration.
#include <random>
#include <vector>

#include <benchmark/benchmark.h>
#include <ceres/rotation.h>

#include <Eigen/Geometry>

#include "badet/geometry/se3.hpp"

namespace {

using badet::SE3d;
using badet::SO3d;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
constexpr int kBatch = 1024;

struct Data {
  std::vector<Vector6d> xi;
  std::vector<SE3d> T;
  std::vector<Eigen::Isometry3d> iso;
  std::vector<Eigen::Vector3d> p;
  Data() {
    std::mt19937_64 rng(1);
    std::normal_distribution<double> n;
    for (int i = 0; i < kBatch; ++i) {
      Vector6d x;
      for (int k = 0; k < 6; ++k) x[k] = n(rng);
      xi.push_back(x);
      T.push_back(SE3d::exp(x));
      iso.emplace_back(T.back().matrix());
      const double z = n(rng), y = n(rng);  // z, y, x: GCC's order of the arguments (unspecified in C++)
      p.emplace_back(n(rng), y, z);
    }
  }
};

const Data& data() {
  static const Data d;
  return d;
}

template <class F>
void run(benchmark::State& state, F f) {
  for (auto _ : state) {
    for (int i = 0; i < kBatch; ++i) f(i);
  }
  state.SetItemsProcessed(state.iterations() * kBatch);
}

void SO3Exp_badet(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(SO3d::exp(data().xi[i].tail<3>()).matrix()); });
}
void SO3Exp_badet_J(benchmark::State& s) {
  run(s, [](int i) {
    Eigen::Matrix3d J;
    benchmark::DoNotOptimize(SO3d::exp(data().xi[i].tail<3>(), &J).matrix());
    benchmark::DoNotOptimize(J);
  });
}
void SO3Exp_Eigen(benchmark::State& s) {
  run(s, [](int i) {
    const Eigen::Vector3d w = data().xi[i].tail<3>();
    const double a = w.norm();
    benchmark::DoNotOptimize(Eigen::AngleAxisd(a, w / a).toRotationMatrix());
  });
}
void SO3Exp_Ceres(benchmark::State& s) {
  run(s, [](int i) {
    double R[9];
    ceres::AngleAxisToRotationMatrix(data().xi[i].tail<3>().data(), R);
    benchmark::DoNotOptimize(R);
  });
}
void SO3Act_badet(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(Eigen::Vector3d(data().T[i].so3() * data().p[i])); });
}
void SO3Act_Ceres(benchmark::State& s) {
  run(s, [](int i) {
    double out[3];
    ceres::AngleAxisRotatePoint(data().xi[i].tail<3>().data(), data().p[i].data(), out);
    benchmark::DoNotOptimize(out);
  });
}
void SO3Act_Ceres_quaternion(benchmark::State& s) {
  run(s, [](int i) {
    const Eigen::Quaterniond& q = data().T[i].so3().unit_quaternion();
    const double wxyz[4] = {q.w(), q.x(), q.y(), q.z()};
    double out[3];
    ceres::UnitQuaternionRotatePoint(wxyz, data().p[i].data(), out);
    benchmark::DoNotOptimize(out);
  });
}
void SE3Exp_badet(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(SE3d::exp(data().xi[i]).translation()); });
}
void SE3Exp_badet_J(benchmark::State& s) {
  run(s, [](int i) {
    Matrix6d J;
    benchmark::DoNotOptimize(SE3d::exp(data().xi[i], &J).translation());
    benchmark::DoNotOptimize(J);
  });
}
void SE3Log_badet(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(data().T[i].log()); });
}
void SE3Log_badet_J(benchmark::State& s) {
  run(s, [](int i) {
    Matrix6d J;
    benchmark::DoNotOptimize(data().T[i].log(&J));
    benchmark::DoNotOptimize(J);
  });
}
void SE3Compose_badet(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(data().T[i] * data().T[(i + 1) % kBatch]); });
}
void SE3Compose_badet_J(benchmark::State& s) {
  run(s, [](int i) {
    Matrix6d J1, J2;
    benchmark::DoNotOptimize(data().T[i].compose(data().T[(i + 1) % kBatch], &J1, &J2));
    benchmark::DoNotOptimize(J1);
  });
}
void SE3Compose_Eigen(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(data().iso[i] * data().iso[(i + 1) % kBatch]); });
}
void SE3Act_badet(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(Eigen::Vector3d(data().T[i] * data().p[i])); });
}
void SE3Act_badet_J(benchmark::State& s) {
  run(s, [](int i) {
    Eigen::Matrix<double, 3, 6> J;
    benchmark::DoNotOptimize(data().T[i].act(data().p[i], &J));
    benchmark::DoNotOptimize(J);
  });
}
void SE3Act_Eigen(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(Eigen::Vector3d(data().iso[i] * data().p[i])); });
}
void SE3Inverse_badet(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(data().T[i].inverse()); });
}
void SE3Inverse_Eigen(benchmark::State& s) {
  run(s, [](int i) { benchmark::DoNotOptimize(data().iso[i].inverse(Eigen::Isometry)); });
}

}  // namespace

BENCHMARK(SO3Exp_badet);
BENCHMARK(SO3Exp_badet_J);
BENCHMARK(SO3Exp_Eigen);
BENCHMARK(SO3Exp_Ceres);
BENCHMARK(SO3Act_badet);
BENCHMARK(SO3Act_Ceres);
BENCHMARK(SO3Act_Ceres_quaternion);
BENCHMARK(SE3Exp_badet);
BENCHMARK(SE3Exp_badet_J);
BENCHMARK(SE3Log_badet);
BENCHMARK(SE3Log_badet_J);
BENCHMARK(SE3Compose_badet);
BENCHMARK(SE3Compose_badet_J);
BENCHMARK(SE3Compose_Eigen);
BENCHMARK(SE3Act_badet);
BENCHMARK(SE3Act_badet_J);
BENCHMARK(SE3Act_Eigen);
BENCHMARK(SE3Inverse_badet);
BENCHMARK(SE3Inverse_Eigen);
BENCHMARK_MAIN();
