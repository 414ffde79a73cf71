#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/QR>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "core/prediction/gmm.h"

namespace foresight::prediction::testing {

// Uniform in (0, 1) from 53 random bits, the same on every standard library.
inline double Uniform(std::mt19937_64* rng) {
  return (static_cast<double>((*rng)() >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

// Standard normal by Box-Muller (one value per call, deterministic for a seed).
inline double Normal(std::mt19937_64* rng) {
  const double u1 = Uniform(rng);
  const double u2 = Uniform(rng);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

// Samples from a mixture: data D x n (cols = samples) and the true component of each sample.
struct MixtureSample {
  Eigen::MatrixXd data;
  std::vector<int> label;
};

inline MixtureSample SampleMixture(const Gmm& gmm, int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  MixtureSample out;
  out.data.resize(gmm.dim(), n);
  out.label.resize(n);
  Eigen::VectorXd z(gmm.dim());
  for (int i = 0; i < n; ++i) {
    const double u = Uniform(&rng);
    int k = 0;
    double acc = gmm.weights()(0);
    while (u > acc && k + 1 < gmm.components()) acc += gmm.weights()(++k);
    for (int d = 0; d < gmm.dim(); ++d) z(d) = Normal(&rng);
    out.data.col(i) = gmm.means().col(k) + gmm.cholesky(k) * z;
    out.label[i] = k;
  }
  return out;
}

// A random symmetric positive definite matrix with eigenvalues in [lo, hi].
inline Eigen::MatrixXd RandomSpd(int d, double lo, double hi, std::mt19937_64* rng) {
  Eigen::MatrixXd a(d, d);
  for (int i = 0; i < d; ++i) {
    for (int j = 0; j < d; ++j) a(i, j) = Normal(rng);
  }
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(a);
  const Eigen::MatrixXd q = qr.householderQ();
  Eigen::VectorXd ev(d);
  for (int i = 0; i < d; ++i) ev(i) = lo + (hi - lo) * Uniform(rng);
  Eigen::MatrixXd s = q * ev.asDiagonal() * q.transpose();
  return 0.5 * (s + s.transpose());
}

}  // namespace foresight::prediction::testing
