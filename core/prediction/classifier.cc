#include "core/prediction/classifier.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/common/demand.h"
#include "core/motion/human_model.h"
#include "core/motion/trajectory.h"
#include "core/prediction/gmr.h"

#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
#define FORESIGHT_X86_DISPATCH 1
#include <immintrin.h>
#else
#define FORESIGHT_X86_DISPATCH 0
#endif

namespace foresight::prediction {
namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();

double LogAddExp(double a, double b) {
  if (a == kNegInf) return b;
  if (b == kNegInf) return a;
  const double m = std::max(a, b);
  return m + std::log1p(std::exp(-std::abs(a - b)));
}

// The larger of the inlier term log(1 - w) + a and the outlier term log(w) + b of the mixture
// log((1 - w) e^a + w e^b): within log 2 of it, and without an exp / log.
double RobustLogDensity(double a, double log_inlier, double log_outlier) {
  return std::max(a + log_inlier, log_outlier);
}

void CheckParams(const PhaseChainParams& p) {
  if (p.states < 2) {
    throw std::invalid_argument("PhaseChainParams.states must be >= 2, got " +
                                std::to_string(p.states));
  }
  if (!(p.covariance_floor > 0.0) || !std::isfinite(p.covariance_floor)) {
    throw std::invalid_argument("PhaseChainParams.covariance_floor must be finite and > 0, got " +
                                std::to_string(p.covariance_floor));
  }
  if (!(p.nominal_postures > 0.0) || !std::isfinite(p.nominal_postures)) {
    throw std::invalid_argument("PhaseChainParams.nominal_postures must be finite and > 0, got " +
                                std::to_string(p.nominal_postures));
  }
}

}  // namespace

PhaseChain::PhaseChain(const Gmm& joint, double phase_begin, double phase_end,
                       const PhaseChainParams& params) {
  CheckParams(params);
  if (joint.dim() < 2) {
    throw std::invalid_argument("PhaseChain: joint GMM needs dimension >= 2 (phase + DoF), got " +
                                std::to_string(joint.dim()));
  }
  if (!std::isfinite(phase_begin) || !std::isfinite(phase_end) || !(phase_end > phase_begin)) {
    throw std::invalid_argument("PhaseChain: phase range [" + std::to_string(phase_begin) + ", " +
                                std::to_string(phase_end) + "] is empty or not finite");
  }
  const Gmr gmr(joint, {0});
  Eigen::MatrixXd phases(1, params.states);
  for (int j = 0; j < params.states; ++j) {
    phases(0, j) = phase_begin + (phase_end - phase_begin) * j / (params.states - 1.0);
  }
  GmrPrediction pred = gmr.Predict(phases);
  means_ = pred.mean;
  for (Eigen::MatrixXd& c : pred.covariances) {
    c.diagonal().array() += params.covariance_floor;
  }
  Build(pred.covariances, params);
}

PhaseChain::PhaseChain(const Eigen::Ref<const Eigen::MatrixXd>& means,
                       const std::vector<Eigen::MatrixXd>& covariances,
                       const PhaseChainParams& params) {
  CheckParams(params);
  if (means.cols() < 2 || means.rows() < 1 ||
      covariances.size() != static_cast<size_t>(means.cols())) {
    throw std::invalid_argument("PhaseChain: need dof x J means (J >= 2) and J covariances, got " +
                                std::to_string(means.rows()) + " x " +
                                std::to_string(means.cols()) + " and " +
                                std::to_string(covariances.size()));
  }
  if (!means.allFinite()) throw std::invalid_argument("PhaseChain: non-finite state mean");
  means_ = means;
  Build(covariances, params);
}

void PhaseChain::Build(const std::vector<Eigen::MatrixXd>& covariances,
                       const PhaseChainParams& params) {
  const int d = dof();
  const int j_count = states();
  whiten_.resize(static_cast<Eigen::Index>(j_count) * d, d);
  whiten_offset_.resize(static_cast<Eigen::Index>(j_count) * d);
  log_norm_.resize(j_count);
  for (int j = 0; j < j_count; ++j) {
    const Eigen::MatrixXd& c = covariances[j];
    if (c.rows() != d || c.cols() != d || !c.allFinite()) {
      throw std::invalid_argument("PhaseChain: covariance of state " + std::to_string(j) +
                                  " is not a finite " + std::to_string(d) + " x " +
                                  std::to_string(d) + " matrix");
    }
    const Eigen::LLT<Eigen::MatrixXd> llt(0.5 * (c + c.transpose()));
    if (llt.info() != Eigen::Success) {
      throw std::invalid_argument("PhaseChain: covariance of state " + std::to_string(j) +
                                  " is not positive definite");
    }
    const Eigen::MatrixXd l = llt.matrixL();
    const Eigen::MatrixXd l_inv =
        l.triangularView<Eigen::Lower>().solve(Eigen::MatrixXd::Identity(d, d));
    whiten_.middleRows(static_cast<Eigen::Index>(j) * d, d) = l_inv;
    whiten_offset_.segment(static_cast<Eigen::Index>(j) * d, d) = l_inv * means_.col(j);
    log_norm_(j) = -0.5 * d * std::log(2.0 * M_PI) - l.diagonal().array().log().sum();
  }
  const double r = std::clamp((j_count - 1.0) / params.nominal_postures, 0.02, 0.9);
  log_transitions_ =
      Eigen::Vector3d(std::log(1.0 - 0.85 * r), std::log(0.7 * r), std::log(0.15 * r));
}

void PhaseChain::EmissionLogDensities(const Eigen::Ref<const Eigen::VectorXd>& q,
                                      Eigen::Ref<Eigen::VectorXd> out) const {
  const int d = dof();
  // z = L^-1 (q - mu) for all states at once: one (J d) x d matrix-vector product.
  Eigen::VectorXd z = whiten_ * q;
  z -= whiten_offset_;
  for (int j = 0; j < states(); ++j) {
    out(j) = log_norm_(j) - 0.5 * z.segment(static_cast<Eigen::Index>(j) * d, d).squaredNorm();
  }
}

namespace {

void CheckSpeedParams(const SpeedMixtureParams& p) {
  if (p.hypotheses < 1) {
    throw std::invalid_argument("SpeedMixtureParams.hypotheses must be >= 1, got " +
                                std::to_string(p.hypotheses));
  }
  if (!(p.min_speed > 0.0) || !(p.max_speed >= p.min_speed) || !std::isfinite(p.max_speed)) {
    throw std::invalid_argument("SpeedMixtureParams: need 0 < min_speed <= max_speed, got " +
                                std::to_string(p.min_speed) + " and " +
                                std::to_string(p.max_speed));
  }
  if (!(p.index_rate > 0.0) || !std::isfinite(p.index_rate)) {
    throw std::invalid_argument("SpeedMixtureParams.index_rate must be finite and > 0, got " +
                                std::to_string(p.index_rate));
  }
  if (!(p.covariance_floor >= 0.0) || !std::isfinite(p.covariance_floor)) {
    throw std::invalid_argument(
        "SpeedMixtureParams.covariance_floor must be finite and >= 0, got " +
        std::to_string(p.covariance_floor));
  }
  if (!(p.prior_log_sd >= 0.0) || !std::isfinite(p.prior_log_sd)) {
    throw std::invalid_argument("SpeedMixtureParams.prior_log_sd must be finite and >= 0, got " +
                                std::to_string(p.prior_log_sd));
  }
  if (!(p.prune_nats > 0.0)) {
    throw std::invalid_argument("SpeedMixtureParams.prune_nats must be > 0, got " +
                                std::to_string(p.prune_nats));
  }
}

// The component-interleaved whitening of SpeedMixture (see its members): lane m of entry e of
// tri is entry e of L_m^-1, lane m of row r of offset / gain is (L_m^-1 mu_q,m)(r) / (L_m^-1
// g_m)(r).
struct WhitenedLanes {
  const double* tri;
  const double* offset;
  const double* gain;
  int dof;
  int lanes;  // a multiple of 4
};

// For every lane m: z_m = L_m^-1 (q - mu_q,m), sq[m] = |z_m|^2, dot[m] = z_m . h_m. Four lanes
// at a time kept in registers, row r of z accumulated then folded into sq and dot, so z is never
// stored. Portable (SSE2 under the default x86-64 flags).
void WhitenPortable(const WhitenedLanes& w, const double* q, double* sq, double* dot) {
  using Block = Eigen::Map<const Eigen::Array4d, Eigen::Unaligned>;
  const int P = w.lanes;
  for (int blk = 0; blk < P; blk += 4) {
    Eigen::Array4d sq4 = Eigen::Array4d::Zero();
    Eigen::Array4d dot4 = Eigen::Array4d::Zero();
    const double* tri = w.tri + blk;
    for (int r = 0; r < w.dof; ++r) {
      const Eigen::Index row = static_cast<Eigen::Index>(r) * P + blk;
      Eigen::Array4d zr = -Block(w.offset + row);
      for (int c = 0; c <= r; ++c, tri += P) zr += Block(tri) * q[c];
      sq4 += zr.square();
      dot4 += zr * Block(w.gain + row);
    }
    Eigen::Map<Eigen::Array4d, Eigen::Unaligned>(sq + blk) = sq4;
    Eigen::Map<Eigen::Array4d, Eigen::Unaligned>(dot + blk) = dot4;
  }
}

#if FORESIGHT_X86_DISPATCH
// WhitenPortable for lanes [first, first + 4 B) with 256-bit registers and fused multiply-adds:
// one instruction per matrix entry and four lanes, where the portable kernel needs four. B > 1
// runs B independent chains of multiply-adds at once, which hides their latency.
template <int B>
__attribute__((target("avx2,fma"))) inline void WhitenBlocksAvx2(const WhitenedLanes& w,
                                                                 const double* q, int first,
                                                                 double* sq, double* dot) {
  constexpr std::ptrdiff_t kAvxLanes = 4;  // doubles per 256-bit register
  const int P = w.lanes;
  __m256d sq_acc[B], dot_acc[B], z[B];
  for (int b = 0; b < B; ++b) sq_acc[b] = dot_acc[b] = _mm256_setzero_pd();
  const double* tri = w.tri + first;
  for (int r = 0; r < w.dof; ++r) {
    const double* offset = w.offset + static_cast<std::ptrdiff_t>(r) * P + first;
    const double* gain = w.gain + static_cast<std::ptrdiff_t>(r) * P + first;
    for (int b = 0; b < B; ++b)
      z[b] = _mm256_sub_pd(_mm256_setzero_pd(), _mm256_loadu_pd(offset + kAvxLanes * b));
    for (int c = 0; c <= r; ++c, tri += P) {
      const __m256d qc = _mm256_broadcast_sd(q + c);
      for (int b = 0; b < B; ++b)
        z[b] = _mm256_fmadd_pd(_mm256_loadu_pd(tri + kAvxLanes * b), qc, z[b]);
    }
    for (int b = 0; b < B; ++b) {
      sq_acc[b] = _mm256_fmadd_pd(z[b], z[b], sq_acc[b]);
      dot_acc[b] = _mm256_fmadd_pd(z[b], _mm256_loadu_pd(gain + kAvxLanes * b), dot_acc[b]);
    }
  }
  for (int b = 0; b < B; ++b) {
    _mm256_storeu_pd(sq + first + kAvxLanes * b, sq_acc[b]);
    _mm256_storeu_pd(dot + first + kAvxLanes * b, dot_acc[b]);
  }
}

// WhitenPortable for CPUs with AVX2 and FMA (chosen at run time, so the binary still runs on
// any x86-64). Equal to it up to rounding.
__attribute__((target("avx2,fma"))) void WhitenAvx2(const WhitenedLanes& w, const double* q,
                                                    double* sq, double* dot) {
  int first = 0;
  for (; first + 8 <= w.lanes; first += 8) WhitenBlocksAvx2<2>(w, q, first, sq, dot);
  if (first < w.lanes) WhitenBlocksAvx2<1>(w, q, first, sq, dot);
}

bool CpuHasAvx2Fma() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}
#endif

}  // namespace

SpeedMixture::SpeedMixture(const Gmm& joint, double phase_per_index, double phase_end,
                           const SpeedMixtureParams& params) {
  CheckSpeedParams(params);
  if (joint.dim() < 2) {
    throw std::invalid_argument("SpeedMixture: joint GMM needs dimension >= 2 (phase + DoF), got " +
                                std::to_string(joint.dim()));
  }
  if (!(phase_per_index > 0.0) || !std::isfinite(phase_per_index) || !(phase_end > 0.0) ||
      !std::isfinite(phase_end)) {
    throw std::invalid_argument("SpeedMixture: phase_per_index " + std::to_string(phase_per_index) +
                                " and phase_end " + std::to_string(phase_end) +
                                " must be finite and > 0");
  }
  dof_ = joint.dim() - 1;
  phase_end_ = phase_end;
  log_phase_end_ = std::log(phase_end);
  prune_nats_ = params.prune_nats;
#if FORESIGHT_X86_DISPATCH
  avx2_ = params.cpu_dispatch && CpuHasAvx2Fma();
#endif
  const int h = params.hypotheses;
  phase_rates_.resize(h);
  log_prior_.resize(h);
  const double lo = std::log(params.min_speed), hi = std::log(params.max_speed);
  for (int k = 0; k < h; ++k) {
    const double log_s = h == 1 ? 0.5 * (lo + hi) : lo + (hi - lo) * k / (h - 1.0);
    phase_rates_(k) = std::exp(log_s) * params.index_rate * phase_per_index;
    log_prior_(k) = params.prior_log_sd > 0.0
                        ? -0.5 * (log_s / params.prior_log_sd) * (log_s / params.prior_log_sd)
                        : 0.0;
  }
  const double top = log_prior_.maxCoeff();
  log_prior_.array() -= top + std::log((log_prior_.array() - top).exp().sum());
  const int K = joint.components();
  const int d = dof_;
  const int P = (K + 3) / 4 * 4;
  padded_ = P;
  const Eigen::Index tri_entries = static_cast<Eigen::Index>(d) * (d + 1) / 2;
  // Padding lanes: zero whitening and a -inf constant, so they never contribute.
  mu_t_ = Eigen::VectorXd::Zero(P);
  base_ = Eigen::VectorXd::Constant(P, kNegInf);
  quad_ = Eigen::VectorXd::Zero(P);
  tri_ = Eigen::VectorXd::Zero(tri_entries * P);
  offset_ = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(d) * P);
  gain_ = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(d) * P);
  for (int m = 0; m < K; ++m) {
    const Eigen::MatrixXd& s = joint.covariances()[m];
    const double var_t = s(0, 0);
    const Eigen::VectorXd g = s.block(1, 0, d, 1) / var_t;
    Eigen::MatrixXd cond = s.block(1, 1, d, d) - g * s.block(0, 1, 1, d);
    cond = 0.5 * (cond + cond.transpose());
    cond.diagonal().array() += params.covariance_floor;
    const Eigen::LLT<Eigen::MatrixXd> llt(cond);
    if (llt.info() != Eigen::Success) {
      throw std::invalid_argument("SpeedMixture: conditional covariance of component " +
                                  std::to_string(m) + " is not positive definite");
    }
    const Eigen::MatrixXd l = llt.matrixL();
    const Eigen::MatrixXd l_inv =
        l.triangularView<Eigen::Lower>().solve(Eigen::MatrixXd::Identity(d, d));
    const Eigen::VectorXd off = l_inv * joint.means().block(1, m, d, 1);
    const Eigen::VectorXd gain = l_inv * g;
    Eigen::Index e = 0;
    for (int r = 0; r < d; ++r) {
      for (int c = 0; c <= r; ++c, ++e) tri_(e * P + m) = l_inv(r, c);
      offset_(static_cast<Eigen::Index>(r) * P + m) = off(r);
      gain_(static_cast<Eigen::Index>(r) * P + m) = gain(r);
    }
    mu_t_(m) = joint.means()(0, m);
    quad_(m) = 1.0 / var_t + gain.squaredNorm();
    base_(m) = std::log(joint.weights()(m)) - 0.5 * std::log(2.0 * M_PI * var_t) -
               0.5 * d * std::log(2.0 * M_PI) - l.diagonal().array().log().sum();
  }
}

double SpeedMixture::Phase(int k, double elapsed_s) const {
  return std::clamp(phase_rates_(k) * elapsed_s, 0.0, phase_end_);
}

void SpeedMixture::LogDensities(double elapsed_s, const Eigen::Ref<const Eigen::VectorXd>& q,
                                const Eigen::Ref<const Eigen::VectorXd>& live,
                                Eigen::Ref<Eigen::VectorXd> out,
                                Eigen::Ref<Eigen::VectorXd> scratch, double skip_below) const {
  using Lanes = Eigen::Map<Eigen::ArrayXd, Eigen::Unaligned>;
  using ConstLanes = Eigen::Map<const Eigen::ArrayXd, Eigen::Unaligned>;
  const int P = padded_;
  Lanes z(scratch.data(), P);
  Lanes sq(scratch.data() + P, P);
  Lanes dot(scratch.data() + 2 * static_cast<std::ptrdiff_t>(P), P);
  Lanes v(scratch.data() + 3 * static_cast<std::ptrdiff_t>(P), P);
  const WhitenedLanes lanes{tri_.data(), offset_.data(), gain_.data(), dof_, P};
#if FORESIGHT_X86_DISPATCH
  if (avx2_) {
    WhitenAvx2(lanes, q.data(), sq.data(), dot.data());
  } else {
    WhitenPortable(lanes, q.data(), sq.data(), dot.data());
  }
#else
  WhitenPortable(lanes, q.data(), sq.data(), dot.data());
#endif
  // Per component the whitened residual |z_m - h_m delta|^2 in delta = t - mu_t,m is
  // |z_m|^2 - 2 delta z_m.h_m + delta^2 |h_m|^2: a = constant term (with the normalisers),
  // b = linear coefficient.
  sq = ConstLanes(base_.data(), P) - 0.5 * sq;
  const ConstLanes mu_t(mu_t_.data(), P);
  const ConstLanes quad(quad_.data(), P);
  // log sum_m e^(v_m) <= max_m v_m + log P (P >= the components).
  const double log_lanes = std::log(static_cast<double>(P));
  if (skip_below > kNegInf) {
    // Component m's term peaks over the phase at sq_m + dot_m^2 / (2 quad_m): when even the
    // sum of those peaks is below skip_below, so is every hypothesis.
    double peak = kNegInf;
    for (int m = 0; m < P; ++m) {
      if (quad(m) > 0.0) peak = std::max(peak, sq(m) + 0.5 * dot(m) * dot(m) / quad(m));
    }
    if (peak + log_lanes < skip_below) {
      for (int k = 0; k < hypotheses(); ++k) {
        if (live(k) != kNegInf) out(k) = kNegInf;
      }
      return;
    }
  }
  for (int k = 0; k < hypotheses(); ++k) {
    if (live(k) == kNegInf) continue;
    const double t = Phase(k, elapsed_s);
    z = t - mu_t;
    v = sq + z * (dot - 0.5 * quad * z);
    const double best = v.maxCoeff();
    if (best + log_lanes < skip_below) {
      out(k) = kNegInf;
      continue;
    }
    double sum = 0.0;
    for (int m = 0; m < P; ++m) {
      const double x = v(m) - best;
      if (x > -40.0) sum += std::exp(x);  // e^-40 of the best cannot change the sum
    }
    out(k) = best + std::log(sum);
  }
}

OutlierModel::OutlierModel(const Eigen::Ref<const Eigen::VectorXd>& mean,
                           const Eigen::Ref<const Eigen::MatrixXd>& covariance, double weight) {
  if (!(weight >= 0.0 && weight < 1.0)) {
    throw std::invalid_argument("OutlierModel: weight " + std::to_string(weight) +
                                " is outside [0, 1)");
  }
  const Eigen::Index d = mean.size();
  if (d == 0 || covariance.rows() != d || covariance.cols() != d) {
    throw std::invalid_argument("OutlierModel: mean of size " + std::to_string(d) + " with a " +
                                std::to_string(covariance.rows()) + " x " +
                                std::to_string(covariance.cols()) + " covariance");
  }
  if (!mean.allFinite() || !covariance.allFinite()) {
    throw std::invalid_argument("OutlierModel: non-finite mean or covariance");
  }
  const Eigen::MatrixXd sym = 0.5 * (covariance + covariance.transpose());
  const Eigen::LLT<Eigen::MatrixXd> llt(sym);
  if (llt.info() != Eigen::Success) {
    throw std::invalid_argument("OutlierModel: covariance is not positive definite");
  }
  const Eigen::MatrixXd l = llt.matrixL();
  weight_ = weight;
  mean_ = mean;
  whiten_ = l.triangularView<Eigen::Lower>().solve(Eigen::MatrixXd::Identity(d, d));
  log_norm_ =
      -0.5 * static_cast<double>(d) * std::log(2.0 * M_PI) - l.diagonal().array().log().sum();
}

OutlierModel OutlierModel::Pooled(const std::vector<const Gmm*>& joints, double weight) {
  if (joints.empty()) throw std::invalid_argument("OutlierModel::Pooled: no mixtures");
  const int dim = joints.front()->dim();
  if (dim < 2) {
    throw std::invalid_argument("OutlierModel::Pooled: mixtures need dimension >= 2, got " +
                                std::to_string(dim));
  }
  const int d = dim - 1;
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(d);
  Eigen::MatrixXd second = Eigen::MatrixXd::Zero(d, d);  // E[q q^T]
  const double share = 1.0 / static_cast<double>(joints.size());
  for (size_t c = 0; c < joints.size(); ++c) {
    const Gmm& g = *joints[c];
    if (g.dim() != dim) {
      throw std::invalid_argument("OutlierModel::Pooled: mixture " + std::to_string(c) +
                                  " has dimension " + std::to_string(g.dim()) + ", expected " +
                                  std::to_string(dim));
    }
    for (int m = 0; m < g.components(); ++m) {
      const double w = share * g.weights()(m);
      const Eigen::VectorXd mu = g.means().block(1, m, d, 1);
      mean += w * mu;
      second += w * (g.covariances()[m].block(1, 1, d, d) + mu * mu.transpose());
    }
  }
  const Eigen::MatrixXd cov = second - mean * mean.transpose();
  return OutlierModel(mean, cov, weight);
}

double OutlierModel::LogDensity(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  FORESIGHT_DEMAND(q.size() == mean_.size());
  // Row by row (allocation-free): z_r = sum_{c <= r} (L^-1)_rc (q_c - mean_c).
  double sq = 0.0;
  for (Eigen::Index r = 0; r < mean_.size(); ++r) {
    double z = 0.0;
    for (Eigen::Index c = 0; c <= r; ++c) z += whiten_(r, c) * (q(c) - mean_(c));
    sq += z * z;
  }
  return log_norm_ - 0.5 * sq;
}

Eigen::Vector3d HandDisplacement(const Eigen::Vector3d& hand, const Eigen::Vector3d& hand_first,
                                 double heading_first) {
  const Eigen::Vector3d d = hand - hand_first;
  const double c = std::cos(heading_first);
  const double s = std::sin(heading_first);
  return Eigen::Vector3d(c * d.x() + s * d.y(), -s * d.x() + c * d.y(), d.z());
}

namespace {

// The human model hand-displacement features are computed with (its default parameters).
const motion::HumanModel& FeatureHuman() {
  static const motion::HumanModel human;
  return human;
}

}  // namespace

Eigen::Vector3d HandDisplacementFeature(const Eigen::Ref<const Eigen::VectorXd>& q,
                                        const Eigen::Ref<const Eigen::VectorXd>& q_first) {
  const motion::HumanModel& human = FeatureHuman();
  const Eigen::Vector3d hand = human.HandPosition(q);
  return HandDisplacement(hand, human.HandPosition(q_first),
                          q_first(static_cast<int>(motion::HumanDof::kPelvisRotZ)));
}

MotionClassifier::Companion::Companion() = default;
MotionClassifier::Companion::Companion(const Companion& other)
    : classifier(other.classifier ? std::make_unique<MotionClassifier>(*other.classifier)
                                  : nullptr) {}
MotionClassifier::Companion& MotionClassifier::Companion::operator=(const Companion& other) {
  if (this != &other) {
    classifier = other.classifier ? std::make_unique<MotionClassifier>(*other.classifier) : nullptr;
  }
  return *this;
}
MotionClassifier::Companion::Companion(Companion&& other) noexcept = default;
MotionClassifier::Companion& MotionClassifier::Companion::operator=(Companion&& other) noexcept =
    default;
MotionClassifier::Companion::~Companion() = default;

namespace {

int ClassCount(const ClassifierModel& m) {
  return static_cast<int>(std::max(m.chains.size(), m.mixtures.size()));
}

// The dof of the experts' features (every expert's, once CheckExperts passed).
int ExpertDof(const ClassifierModel& m) {
  return m.chains.empty() ? m.mixtures.front().dof() : m.chains.front().dof();
}

// The size of the postures the model takes.
int PostureDof(const ClassifierModel& m) {
  return m.features == FeatureKind::kHandDisplacement ? motion::kHumanDof : ExpertDof(m);
}

// Experts present, one per class of each kind, all of one dof.
void CheckExperts(const ClassifierModel& m) {
  if (m.chains.empty() && m.mixtures.empty()) {
    throw std::invalid_argument("MotionClassifier: model has no classes");
  }
  if (!m.chains.empty() && !m.mixtures.empty() && m.chains.size() != m.mixtures.size()) {
    throw std::invalid_argument("MotionClassifier: " + std::to_string(m.chains.size()) +
                                " phase chains but " + std::to_string(m.mixtures.size()) +
                                " speed mixtures");
  }
  const int d = ExpertDof(m);
  for (size_t c = 0; c < m.chains.size(); ++c) {
    if (m.chains[c].dof() != d) {
      throw std::invalid_argument("MotionClassifier: chain of class " + std::to_string(c) +
                                  " has " + std::to_string(m.chains[c].dof()) + " DoF, expected " +
                                  std::to_string(d));
    }
  }
  for (size_t c = 0; c < m.mixtures.size(); ++c) {
    if (m.mixtures[c].dof() != d) {
      throw std::invalid_argument("MotionClassifier: speed mixture of class " + std::to_string(c) +
                                  " has " + std::to_string(m.mixtures[c].dof()) +
                                  " DoF, expected " + std::to_string(d));
    }
  }
}

// Relative DoF that index the features; a progress step that the calibration's key can use.
void CheckFeaturesAndProgress(const ClassifierModel& m) {
  const int d = ExpertDof(m);
  for (size_t i = 0; i < m.relative_dofs.size(); ++i) {
    const int r = m.relative_dofs[i];
    if (r < 0 || r >= d || (i > 0 && r <= m.relative_dofs[i - 1])) {
      throw std::invalid_argument("MotionClassifier: relative DoF " + std::to_string(r) +
                                  " (entry " + std::to_string(i) +
                                  ") is not an increasing index in [0, " + std::to_string(d) + ")");
    }
  }
  if (!(m.progress_step >= 0.0) || !std::isfinite(m.progress_step)) {
    std::ostringstream msg;
    msg << "MotionClassifier: progress_step " << m.progress_step << " is not finite and >= 0";
    throw std::invalid_argument(msg.str());
  }
  if (m.calibration.calibrated && m.calibration.key == CalibrationKey::kProgress &&
      !(m.progress_step > 0.0)) {
    throw std::invalid_argument(
        "MotionClassifier: the calibration is keyed on progress but the model has no "
        "progress_step");
  }
}

// None, one shared or one per class, each of the experts' dof.
void CheckOutliers(const ClassifierModel& m) {
  if (m.outliers.size() > 1 && static_cast<int>(m.outliers.size()) != ClassCount(m)) {
    throw std::invalid_argument("MotionClassifier: " + std::to_string(m.outliers.size()) +
                                " outlier models for " + std::to_string(ClassCount(m)) +
                                " classes");
  }
  for (size_t i = 0; i < m.outliers.size(); ++i) {
    if (m.outliers[i].dof() != ExpertDof(m)) {
      throw std::invalid_argument("MotionClassifier: outlier model " + std::to_string(i) + " has " +
                                  std::to_string(m.outliers[i].dof()) + " DoF, the experts " +
                                  std::to_string(ExpertDof(m)));
    }
  }
  const bool hand = m.features == FeatureKind::kHandDisplacement;
  if (hand && (ExpertDof(m) != 3 || !m.relative_dofs.empty())) {
    throw std::invalid_argument(
        "MotionClassifier: hand-displacement features need experts of dof 3 and no relative "
        "DoF; the experts have dof " +
        std::to_string(ExpertDof(m)) + " and " + std::to_string(m.relative_dofs.size()) +
        " relative DoF are listed");
  }
}

// A valid model of its own, without a companion, of as many classes and postures, at a finite
// positive weight.
void CheckCompanion(const ClassifierModel& m) {
  if (!m.companion) return;
  if (m.companion->companion) {
    throw std::invalid_argument("MotionClassifier: the companion model has a companion itself");
  }
  if (!(m.companion_weight > 0.0) || !std::isfinite(m.companion_weight)) {
    std::ostringstream msg;
    msg << "MotionClassifier: companion weight " << m.companion_weight << " is not finite and > 0";
    throw std::invalid_argument(msg.str());
  }
  try {
    CheckClassifierModel(*m.companion);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("companion model: ") + e.what());
  }
  const ClassifierModel& other = *m.companion;
  if (ClassCount(other) != ClassCount(m) || PostureDof(other) != PostureDof(m)) {
    throw std::invalid_argument(
        "MotionClassifier: the companion model has " + std::to_string(ClassCount(other)) +
        " classes and postures of " + std::to_string(PostureDof(other)) + " DoF, this one " +
        std::to_string(ClassCount(m)) + " and " + std::to_string(PostureDof(m)));
  }
}

}  // namespace

void CheckClassifierModel(const ClassifierModel& model) {
  CheckExperts(model);
  CheckFeaturesAndProgress(model);
  CheckOutliers(model);
  CheckCompanion(model);
}

std::shared_ptr<const ClassifierModel> CheckedClassifierModel(ClassifierModel model) {
  CheckClassifierModel(model);
  return std::make_shared<const ClassifierModel>(std::move(model));
}

MotionClassifier::MotionClassifier(std::shared_ptr<const ClassifierModel> model)
    : model_(std::move(model)) {
  if (!model_) throw std::invalid_argument("MotionClassifier: null model");
  CheckClassifierModel(*model_);
  const ClassifierModel& m = *model_;
  num_classes_ = ClassCount(m);
  int max_states = 0, max_hyp = 0, max_scratch = 0;
  for (const PhaseChain& chain : m.chains) max_states = std::max(max_states, chain.states());
  for (const SpeedMixture& mix : m.mixtures) {
    max_hyp = std::max(max_hyp, mix.hypotheses());
    max_scratch = std::max(max_scratch, mix.ScratchSize());
  }
  emission_.resize(max_states);
  next_.resize(max_states);
  alpha_.resize(m.chains.size());
  for (size_t c = 0; c < alpha_.size(); ++c) alpha_[c].resize(m.chains[c].states());
  speed_ll_.resize(m.mixtures.size());
  for (size_t c = 0; c < speed_ll_.size(); ++c) speed_ll_[c].resize(m.mixtures[c].hypotheses());
  speed_new_.resize(max_hyp);
  speed_scratch_.resize(max_scratch);
  inlier_log_.resize(static_cast<Eigen::Index>(m.outliers.size()));
  outlier_log_.resize(static_cast<Eigen::Index>(m.outliers.size()));
  for (size_t i = 0; i < m.outliers.size(); ++i) {
    inlier_log_(static_cast<Eigen::Index>(i)) = std::log1p(-m.outliers[i].weight());
  }
  if (m.companion) companion_.classifier = std::make_unique<MotionClassifier>(m.companion);
  last_q_.resize(PostureDof(m));
  first_q_ = Eigen::VectorXd::Zero(PostureDof(m));
  feature_.resize(ExpertDof(m));
  Reset();
}

void MotionClassifier::Reset() {
  scores_ = Eigen::VectorXd::Zero(num_classes());
  chain_scores_ = Eigen::VectorXd::Zero(num_classes());
  speed_scores_ = Eigen::VectorXd::Zero(num_classes());
  robust_speed_ = Eigen::VectorXd::Zero(num_classes());
  for (Eigen::VectorXd& a : alpha_) a.setConstant(kNegInf);
  for (size_t c = 0; c < speed_ll_.size(); ++c) speed_ll_[c] = model_->mixtures[c].log_prior();
  last_time_ = 0.0;
  first_time_ = 0.0;
  reach_ = 0.0;
  postures_ = 0;
  distinct_ = 0;
  hand_first_.setZero();
  if (companion_.classifier) companion_.classifier->Reset();
}

bool MotionClassifier::Update(double time_s, const Eigen::Ref<const Eigen::VectorXd>& q) {
  const int d = static_cast<int>(last_q_.size());
  if (q.size() != d) {
    throw std::invalid_argument("MotionClassifier::Update: posture has " +
                                std::to_string(q.size()) + " DoF, the model has " +
                                std::to_string(d));
  }
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    if (!std::isfinite(q(i))) {
      std::ostringstream msg;
      msg << "MotionClassifier::Update: DoF " << i << " of the posture at t = " << time_s
          << " s is " << q(i);
      throw std::invalid_argument(msg.str());
    }
  }
  if (!std::isfinite(time_s)) {
    std::ostringstream msg;
    msg << "MotionClassifier::Update: timestamp " << time_s << " is not finite";
    throw std::invalid_argument(msg.str());
  }
  if (postures_ > 0 && time_s < last_time_) {
    std::ostringstream msg;
    msg.precision(17);
    msg << "MotionClassifier::Update: timestamp " << time_s << " s goes backwards (previous "
        << last_time_ << " s)";
    throw std::invalid_argument(msg.str());
  }
  return Accept(time_s, q);
}

bool MotionClassifier::Accept(double time_s, const Eigen::Ref<const Eigen::VectorXd>& q) {
  // The companion takes the same postures at the same times, so it needs no checks of its own.
  if (companion_.classifier) companion_.classifier->Accept(time_s, q);
  const bool repeat = postures_ > 0 && q == last_q_;
  if (postures_ == 0) first_time_ = time_s;
  ++postures_;
  last_time_ = time_s;
  if (repeat) return false;
  last_q_ = q;
  const bool first = distinct_ == 0;
  ++distinct_;
  ComputeFeatures(q, first);
  ComputeOutlierLevels();
  AdvanceChains(first);
  AdvanceSpeedMixtures(time_s - first_time_);
  SumScores();
  return true;
}

void MotionClassifier::ComputeFeatures(const Eigen::Ref<const Eigen::VectorXd>& q, bool first) {
  if (first) {
    first_q_ = q;
  } else {
    reach_ = std::max(reach_, (q - first_q_).norm());
  }
  if (model_->features == FeatureKind::kHandDisplacement) {
    const Eigen::Vector3d hand_now = FeatureHuman().HandPosition(q);
    if (first) hand_first_ = hand_now;
    const double heading = first_q_(static_cast<int>(motion::HumanDof::kPelvisRotZ));
    feature_ = HandDisplacement(hand_now, hand_first_, heading);
  } else {
    feature_ = q;
    for (const int r : model_->relative_dofs) feature_(r) -= first_q_(r);
  }
}

void MotionClassifier::ComputeOutlierLevels() {
  const std::vector<OutlierModel>& outliers = model_->outliers;
  for (size_t i = 0; i < outliers.size(); ++i) {
    const double w = outliers[i].weight();
    outlier_log_(static_cast<Eigen::Index>(i)) =
        w > 0.0 ? std::log(w) + outliers[i].LogDensity(feature_) : kNegInf;
  }
}

Eigen::Index MotionClassifier::OutlierOf(int c) const {
  return static_cast<Eigen::Index>(model_->outliers.size() == 1 ? 0 : c);
}

void MotionClassifier::AdvanceChains(bool first) {
  const bool robust = !model_->outliers.empty();
  for (int c = 0; c < static_cast<int>(model_->chains.size()); ++c) {
    const PhaseChain& chain = model_->chains[c];
    const int j_count = chain.states();
    Eigen::Ref<Eigen::VectorXd> e = emission_.head(j_count);
    chain.EmissionLogDensities(feature_, e);
    if (robust) {
      const double log_inlier = inlier_log_(OutlierOf(c));
      const double log_outlier = outlier_log_(OutlierOf(c));
      for (int j = 0; j < j_count; ++j) e(j) = RobustLogDensity(e(j), log_inlier, log_outlier);
    }
    Eigen::VectorXd& a = alpha_[c];
    double total = kNegInf;
    if (first) {
      a.setConstant(kNegInf);
      a(0) = e(0);
      total = e(0);
    } else {
      const Eigen::Vector3d& lt = chain.log_transitions();
      for (int j = 0; j < j_count; ++j) {
        double v = a(j) + (j == j_count - 1 ? 0.0 : lt(0));  // the last state absorbs
        if (j >= 1) v = LogAddExp(v, a(j - 1) + lt(1));
        if (j >= 2) v = LogAddExp(v, a(j - 2) + lt(2));
        next_(j) = v + e(j);
        total = LogAddExp(total, next_(j));
      }
      a = next_.head(j_count);
    }
    // Renormalise to keep the forward variables near 0; the score carries the level.
    if (total == kNegInf) {
      chain_scores_(c) = kNegInf;
    } else {
      a.array() -= total;
      chain_scores_(c) += total;
    }
  }
}

void MotionClassifier::AdvanceSpeedMixtures(double elapsed) {
  const bool robust = !model_->outliers.empty();
  const bool per_hypothesis = robust && model_->outlier_per_hypothesis;
  for (int c = 0; c < static_cast<int>(model_->mixtures.size()); ++c) {
    const SpeedMixture& mix = model_->mixtures[c];
    const int h = mix.hypotheses();
    Eigen::VectorXd& ll = speed_ll_[c];
    Eigen::Ref<Eigen::VectorXd> dens = speed_new_.head(h);
    // The outlier level of the joint [phase, q] density: the outlier Gaussian spread uniformly
    // over the phase.
    const double log_inlier = robust ? inlier_log_(OutlierOf(c)) : 0.0;
    const double log_outlier = robust ? outlier_log_(OutlierOf(c)) - mix.log_phase_end() : kNegInf;
    if (per_hypothesis) {
      // Densities below the outlier level are floored there: they need not be computed.
      mix.LogDensities(elapsed, feature_, ll, dens, speed_scratch_, log_outlier - log_inlier);
      for (int k = 0; k < h; ++k) dens(k) = RobustLogDensity(dens(k), log_inlier, log_outlier);
    } else {
      mix.LogDensities(elapsed, feature_, ll, dens, speed_scratch_);
    }
    double best = kNegInf;
    for (int k = 0; k < h; ++k) {
      if (ll(k) == kNegInf) continue;
      ll(k) += dens(k);
      best = std::max(best, ll(k));
    }
    const double previous = speed_scores_(c);
    if (best == kNegInf) {
      speed_scores_(c) = kNegInf;
      if (robust && !per_hypothesis) robust_speed_(c) += log_outlier;
      continue;
    }
    // Bayesian model average over the speed hypotheses (prior in ll); drop the hopeless ones.
    double sum = 0.0;
    for (int k = 0; k < h; ++k) {
      if (ll(k) == kNegInf) continue;
      if (ll(k) < best - mix.prune_nats()) {
        ll(k) = kNegInf;
      } else {
        sum += std::exp(ll(k) - best);
      }
    }
    speed_scores_(c) = best + std::log(sum);
    if (robust && !per_hypothesis) {
      // The posture's predictive density under the class (the speed-averaged increment) mixed
      // with the outlier Gaussian; the hypotheses themselves are scored as before, so pruning
      // (and the per-posture cost) is unchanged.
      const double increment = previous == kNegInf ? kNegInf : speed_scores_(c) - previous;
      robust_speed_(c) += RobustLogDensity(increment, log_inlier, log_outlier);
    }
  }
}

void MotionClassifier::SumScores() {
  const bool robust_increments = !model_->outliers.empty() && !model_->outlier_per_hypothesis;
  scores_.setZero();
  if (!model_->chains.empty()) scores_ += chain_scores_;
  if (!model_->mixtures.empty()) scores_ += robust_increments ? robust_speed_ : speed_scores_;
  if (companion_.classifier) scores_ += model_->companion_weight * companion_.classifier->scores();
}

double MotionClassifier::progress() const {
  if (distinct_ == 0) return 1.0;
  if (!(model_->progress_step > 0.0)) return distinct_;
  return 1.0 + reach_ / model_->progress_step;
}

double MotionClassifier::calibration_coordinate() const {
  return model_->calibration.key == CalibrationKey::kProgress ? progress() : std::max(1, distinct_);
}

Eigen::VectorXd MotionClassifier::Posterior() const {
  if (distinct_ == 0) return Eigen::VectorXd::Constant(num_classes(), 1.0 / num_classes());
  return CalibratedPosterior(model_->calibration, scores_, calibration_coordinate());
}

Eigen::VectorXd MotionClassifier::PhaseEstimate() const {
  Eigen::VectorXd out = Eigen::VectorXd::Zero(num_classes());
  if (distinct_ == 0) return out;
  if (model_->chains.empty()) {
    const double elapsed = last_time_ - first_time_;
    for (int c = 0; c < num_classes(); ++c) {
      const SpeedMixture& mix = model_->mixtures[c];
      const Eigen::VectorXd& ll = speed_ll_[c];
      const double best = ll.maxCoeff();
      double num = 0.0, den = 0.0;
      for (int k = 0; k < mix.hypotheses(); ++k) {
        if (ll(k) == kNegInf) continue;
        const double w = std::exp(ll(k) - best);
        num += w * mix.Phase(k, elapsed);
        den += w;
      }
      out(c) = den > 0.0 ? num / den / mix.phase_end() : 0.0;
    }
    return out;
  }
  for (int c = 0; c < num_classes(); ++c) {
    const Eigen::VectorXd& a = alpha_[c];
    double num = 0.0, den = 0.0;
    for (Eigen::Index j = 0; j < a.size(); ++j) {
      const double w = std::exp(a(j));
      num += w * static_cast<double>(j);
      den += w;
    }
    out(c) = den > 0.0 ? num / den / static_cast<double>(a.size() - 1) : 0.0;
  }
  return out;
}

}  // namespace foresight::prediction
