#include "core/prediction/gmm.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/common/cancel.h"
#include "core/common/demand.h"

namespace foresight::prediction {
namespace {

using Eigen::Index;

constexpr double kLog2Pi = 1.837877066409345483560659472811;
constexpr double kNegInf = -std::numeric_limits<double>::infinity();
constexpr int kStackDim = 64;
constexpr int kBlock = 16;  // samples per E-step block
using BlockArray = Eigen::Array<double, kBlock, 1>;

std::string Fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

std::string Str(Index v) { return std::to_string(v); }

// Throws naming the first non-finite entry of x.
void RequireFinite(const Eigen::Ref<const Eigen::MatrixXd>& x, const std::string& what) {
  if (x.allFinite()) return;
  for (Index j = 0; j < x.cols(); ++j) {
    for (Index i = 0; i < x.rows(); ++i) {
      if (!std::isfinite(x(i, j))) {
        throw std::invalid_argument(what + ": non-finite value " + Fmt(x(i, j)) + " at row " +
                                    Str(i) + ", column " + Str(j));
      }
    }
  }
}

// Accumulates log(sum exp(v)) over a stream of values without storing them.
class StreamingLogSumExp {
 public:
  void Add(double v) {
    if (v == kNegInf) return;
    if (v > max_) {
      sum_ = sum_ * std::exp(max_ - v) + 1.0;
      max_ = v;
    } else {
      sum_ += std::exp(v - max_);
    }
  }
  double Result() const { return sum_ > 0.0 ? max_ + std::log(sum_) : kNegInf; }

 private:
  double max_ = kNegInf;
  double sum_ = 0.0;
};

// sum_i log L_ii for a lower Cholesky factor.
double HalfLogDet(const Eigen::MatrixXd& l) { return l.diagonal().array().log().sum(); }

}  // namespace

// ------------------------------------------------------------------------------------------------
// Gmm

Gmm::Gmm(Eigen::VectorXd weights, Eigen::MatrixXd means, std::vector<Eigen::MatrixXd> covariances)
    : weights_(std::move(weights)), means_(std::move(means)), covariances_(std::move(covariances)) {
  const Index k_count = weights_.size();
  const Index d = means_.rows();
  if (k_count == 0) throw std::invalid_argument("Gmm: no components (0 weights)");
  if (d == 0) throw std::invalid_argument("Gmm: dimension 0 (the means have 0 rows)");
  if (means_.cols() != k_count) {
    throw std::invalid_argument("Gmm: means are " + Str(d) + " x " + Str(means_.cols()) +
                                " but there are " + Str(k_count) + " weights");
  }
  if (static_cast<Index>(covariances_.size()) != k_count) {
    throw std::invalid_argument("Gmm: " + Str(static_cast<Index>(covariances_.size())) +
                                " covariances for " + Str(k_count) + " components");
  }
  RequireFinite(weights_, "Gmm weights");
  RequireFinite(means_, "Gmm means");
  for (Index k = 0; k < k_count; ++k) {
    if (weights_(k) < 0.0) {
      throw std::invalid_argument("Gmm: weight of component " + Str(k) + " is negative (" +
                                  Fmt(weights_(k)) + ")");
    }
  }
  const double sum = weights_.sum();
  if (std::abs(sum - 1.0) > 1e-6) {
    throw std::invalid_argument("Gmm: weights sum to " + Fmt(sum) + ", not 1 (tolerance 1e-6)");
  }
  weights_ /= sum;
  log_weights_ = weights_.array().log().matrix();

  cholesky_.resize(k_count);
  log_normalizers_.resize(k_count);
  Eigen::LLT<Eigen::MatrixXd> llt(d);
  for (Index k = 0; k < k_count; ++k) {
    Eigen::MatrixXd& s = covariances_[k];
    const std::string name = "Gmm: covariance of component " + Str(k);
    if (s.rows() != d || s.cols() != d) {
      throw std::invalid_argument(name + " is " + Str(s.rows()) + " x " + Str(s.cols()) +
                                  ", expected " + Str(d) + " x " + Str(d));
    }
    RequireFinite(s, name);
    const double scale = s.cwiseAbs().maxCoeff();
    for (Index j = 0; j < d; ++j) {
      for (Index i = j + 1; i < d; ++i) {
        if (std::abs(s(i, j) - s(j, i)) > 1e-9 * scale) {
          throw std::invalid_argument(name + " is not symmetric: (" + Str(i) + "," + Str(j) +
                                      ") = " + Fmt(s(i, j)) + " but (" + Str(j) + "," + Str(i) +
                                      ") = " + Fmt(s(j, i)));
        }
        const double mean = 0.5 * (s(i, j) + s(j, i));
        s(i, j) = mean;
        s(j, i) = mean;
      }
    }
    llt.compute(s);
    const double half_log_det =
        llt.info() == Eigen::Success ? HalfLogDet(llt.matrixLLT()) : kNegInf;
    if (!std::isfinite(half_log_det)) {
      throw std::invalid_argument(name + " is not positive definite (diagonal " +
                                  Fmt(s.diagonal().minCoeff()) + " .. " +
                                  Fmt(s.diagonal().maxCoeff()) + ")");
    }
    cholesky_[k] = llt.matrixL();
    log_normalizers_(k) = -0.5 * static_cast<double>(d) * kLog2Pi - half_log_det;
  }
}

double Gmm::LogDensity(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  if (x.size() != dim()) {
    throw std::invalid_argument("Gmm::LogDensity: sample has " + Str(x.size()) +
                                " entries, the model has dimension " + Str(dim()));
  }
  RequireFinite(x, "Gmm::LogDensity sample");
  const Index d = dim();
  double stack[kStackDim];
  Eigen::VectorXd heap;
  if (d > kStackDim) heap.resize(d);
  Eigen::Map<Eigen::VectorXd> z(d > kStackDim ? heap.data() : stack, d);
  StreamingLogSumExp lse;
  for (int k = 0; k < components(); ++k) {
    z = x - means_.col(k);
    cholesky_[k].triangularView<Eigen::Lower>().solveInPlace(z);
    lse.Add(log_weights_(k) + log_normalizers_(k) - 0.5 * z.squaredNorm());
  }
  return lse.Result();
}

Eigen::MatrixXd Gmm::ComponentLogDensities(const Eigen::Ref<const Eigen::MatrixXd>& x) const {
  if (x.rows() != dim()) {
    throw std::invalid_argument("Gmm: samples have " + Str(x.rows()) +
                                " rows, the model has dimension " + Str(dim()));
  }
  RequireFinite(x, "Gmm samples");
  Eigen::MatrixXd out(components(), x.cols());
  Eigen::MatrixXd z(dim(), x.cols());
  for (int k = 0; k < components(); ++k) {
    z = x.colwise() - means_.col(k);
    cholesky_[k].triangularView<Eigen::Lower>().solveInPlace(z);
    out.row(k) = ((log_weights_(k) + log_normalizers_(k)) - 0.5 * z.colwise().squaredNorm().array())
                     .matrix();
  }
  return out;
}

Eigen::VectorXd Gmm::LogDensities(const Eigen::Ref<const Eigen::MatrixXd>& x) const {
  const Eigen::MatrixXd lp = ComponentLogDensities(x);
  Eigen::VectorXd out(x.cols());
  for (Index n = 0; n < lp.cols(); ++n) {
    const double m = lp.col(n).maxCoeff();
    out(n) = m == kNegInf ? kNegInf : m + std::log((lp.col(n).array() - m).exp().sum());
  }
  return out;
}

Gmm Gmm::Marginal(const std::vector<int>& dims) const {
  if (dims.empty()) throw std::invalid_argument("Gmm::Marginal: no dimensions given");
  std::vector<bool> seen(dim(), false);
  for (int i : dims) {
    if (i < 0 || i >= dim()) {
      throw std::invalid_argument("Gmm::Marginal: dimension " + std::to_string(i) +
                                  " outside [0, " + std::to_string(dim()) + ")");
    }
    if (seen[i]) {
      throw std::invalid_argument("Gmm::Marginal: dimension " + std::to_string(i) +
                                  " listed twice");
    }
    seen[i] = true;
  }
  const Index m = static_cast<Index>(dims.size());
  Eigen::MatrixXd means(m, components());
  std::vector<Eigen::MatrixXd> covs(components(), Eigen::MatrixXd(m, m));
  for (int k = 0; k < components(); ++k) {
    for (Index a = 0; a < m; ++a) {
      means(a, k) = means_(dims[a], k);
      for (Index b = 0; b < m; ++b) covs[k](a, b) = covariances_[k](dims[a], dims[b]);
    }
  }
  return Gmm(weights_, std::move(means), std::move(covs));
}

// ------------------------------------------------------------------------------------------------
// Deduplication

UniqueColumns DeduplicateColumns(const Eigen::Ref<const Eigen::MatrixXd>& data) {
  RequireFinite(data, "DeduplicateColumns data");
  const Index n = data.cols();
  const Index d = data.rows();
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  auto less = [&](int a, int b) {
    for (Index i = 0; i < d; ++i) {
      if (data(i, a) < data(i, b)) return true;
      if (data(i, b) < data(i, a)) return false;
    }
    return false;
  };
  std::stable_sort(order.begin(), order.end(), less);

  // Groups of equal columns; stable sorting makes each group's first member its first occurrence.
  std::vector<int> group_first;  // first occurrence of each group
  std::vector<int> group_of(n);  // group of each original column
  for (Index i = 0; i < n; ++i) {
    if (i == 0 || less(order[i - 1], order[i])) group_first.push_back(order[i]);
    group_of[order[i]] = static_cast<int>(group_first.size()) - 1;
  }
  // Renumber the groups by first occurrence.
  const Index u = static_cast<Index>(group_first.size());
  std::vector<int> by_first(u);
  std::iota(by_first.begin(), by_first.end(), 0);
  std::sort(by_first.begin(), by_first.end(),
            [&](int a, int b) { return group_first[a] < group_first[b]; });
  std::vector<int> rank(u);
  for (Index r = 0; r < u; ++r) rank[by_first[r]] = static_cast<int>(r);

  UniqueColumns out;
  out.data.resize(d, u);
  out.counts = Eigen::VectorXd::Zero(u);
  out.index.resize(n);
  for (Index r = 0; r < u; ++r) out.data.col(r) = data.col(group_first[by_first[r]]);
  for (Index i = 0; i < n; ++i) {
    out.index[i] = rank[group_of[i]];
    out.counts(out.index[i]) += 1.0;
  }
  return out;
}

// ------------------------------------------------------------------------------------------------
// EM

namespace {

void ValidateParams(const GmmFitParams& p, bool use_k) {
  auto fail = [](const std::string& field, const std::string& value, const std::string& rule) {
    throw std::invalid_argument("GmmFitParams." + field + " = " + value + " " + rule);
  };
  if (use_k && p.components < 1) fail("components", Str(p.components), "must be >= 1");
  if (p.max_iterations < 1) fail("max_iterations", Str(p.max_iterations), "must be >= 1");
  if (p.min_iterations < 0 || p.min_iterations > p.max_iterations) {
    fail("min_iterations", Str(p.min_iterations),
         "must be in [0, max_iterations = " + Str(p.max_iterations) + "]");
  }
  if (!(p.tolerance >= 0.0) || !std::isfinite(p.tolerance)) {
    fail("tolerance", Fmt(p.tolerance), "must be finite and >= 0");
  }
  if (!(p.covariance_floor > 0.0) || !std::isfinite(p.covariance_floor)) {
    fail("covariance_floor", Fmt(p.covariance_floor), "must be finite and > 0");
  }
  if (p.kmeans_iterations < 0) fail("kmeans_iterations", Str(p.kmeans_iterations), "must be >= 0");
  if (p.max_reseeds < 0) fail("max_reseeds", Str(p.max_reseeds), "must be >= 0");
  if (use_k && p.restarts < 1) fail("restarts", Str(p.restarts), "must be >= 1");
  if (!(p.responsibility_cutoff >= 0.0 && p.responsibility_cutoff <= 1e-6)) {
    fail("responsibility_cutoff", Fmt(p.responsibility_cutoff), "must be in [0, 1e-6]");
  }
}

void ValidateMinWeight(const GmmFitParams& p, int k) {
  if (!(p.min_component_weight >= 0.0 && p.min_component_weight * k < 1.0)) {
    throw std::invalid_argument(
        "GmmFitParams.min_component_weight = " + Fmt(p.min_component_weight) +
        " must be in [0, 1/K) for K = " + Str(k));
  }
}

// Validates data and weights; returns the number of positively weighted samples.
Index ValidateData(const Eigen::Ref<const Eigen::MatrixXd>& x,
                   const Eigen::Ref<const Eigen::VectorXd>& w, const char* fn) {
  const std::string f = fn;
  if (x.rows() == 0) throw std::invalid_argument(f + ": data have dimension D = 0 (no rows)");
  if (x.cols() == 0) throw std::invalid_argument(f + ": no samples (data have 0 columns)");
  RequireFinite(x, f + " data");
  if (w.size() != x.cols()) {
    throw std::invalid_argument(f + ": " + Str(w.size()) + " weights for " + Str(x.cols()) +
                                " samples");
  }
  Index positive = 0;
  for (Index n = 0; n < w.size(); ++n) {
    if (!std::isfinite(w(n)) || w(n) < 0.0) {
      throw std::invalid_argument(f + ": weight " + Str(n) + " = " + Fmt(w(n)) +
                                  " (weights must be finite and >= 0)");
    }
    if (w(n) > 0.0) ++positive;
  }
  if (positive == 0) throw std::invalid_argument(f + ": every weight is 0");
  return positive;
}

// The samples EM runs on: deduplicated (if asked) and without the zero-weight ones.
struct PreparedData {
  Eigen::MatrixXd x;
  Eigen::VectorXd w;
};

PreparedData Prepare(const Eigen::Ref<const Eigen::MatrixXd>& x,
                     const Eigen::Ref<const Eigen::VectorXd>& w, bool deduplicate) {
  UniqueColumns unique;
  Eigen::VectorXd merged;
  if (deduplicate) {
    unique = DeduplicateColumns(x);
    merged = Eigen::VectorXd::Zero(unique.data.cols());
    for (Index n = 0; n < x.cols(); ++n) merged(unique.index[n]) += w(n);
  }
  using MatrixRef = Eigen::Ref<const Eigen::MatrixXd>;
  using VectorRef = Eigen::Ref<const Eigen::VectorXd>;
  const MatrixRef source = deduplicate ? MatrixRef(unique.data) : x;
  const VectorRef weight = deduplicate ? VectorRef(merged) : w;
  PreparedData out;
  const Index keep = (weight.array() > 0.0).count();
  out.x.resize(x.rows(), keep);
  out.w.resize(keep);
  for (Index i = 0, j = 0; i < weight.size(); ++i) {
    if (weight(i) > 0.0) {
      out.x.col(j) = source.col(i);
      out.w(j) = weight(i);
      ++j;
    }
  }
  return out;
}

// Uniform double in [0, 1) from 53 random bits (the same on every standard library).
double Uniform01(std::mt19937_64* rng) {
  return static_cast<double>((*rng)() >> 11) * (1.0 / 9007199254740992.0);
}

// All EM state and scratch for one fit; allocated once, reused by every iteration.
class EmFitter {
 public:
  EmFitter(const Eigen::MatrixXd& x, const Eigen::VectorXd& w, int k, const GmmFitParams& p)
      : x_(x),
        w_(w),
        d_(x.rows()),
        n_(x.cols()),
        k_(k),
        p_(p),
        total_weight_(w.sum()),
        mass_guard_(10.0 * std::numeric_limits<double>::epsilon() * w.sum() /
                    static_cast<double>(x.cols())),
        weights_(k),
        means_(d_, k),
        covs_(k, Eigen::MatrixXd::Zero(d_, d_)),
        log_norm_(k),
        nk_(k),
        resp_(n_, k),
        gathered_(d_, n_),
        lse_(n_),
        xt_(((n_ + kBlock - 1) / kBlock) * kBlock, d_),
        inv_diag_(d_, k),
        data_var_(d_),
        perm_(d_, k),
        permuted_means_(d_, k),
        permuted_(d_, d_),
        block_logp_(static_cast<size_t>(kBlock) * k),
        block_z_(kBlock, d_),
        block_best_((n_ + kBlock - 1) / kBlock, 0),
        active_(static_cast<size_t>((n_ + kBlock - 1) / kBlock) * k, 1),
        picked_(n_),
        mean_acc_(d_),
        prune_(p.responsibility_cutoff > 0.0),
        prune_margin_(prune_ ? std::log(1e4 / p.responsibility_cutoff) : 0.0) {
    // Built in place: copying a not-yet-computed LLT reads its uninitialised status.
    llt_.reserve(k);
    for (int i = 0; i < k; ++i) llt_.emplace_back(d_);
    xt_.topRows(n_) = x_.transpose();
    // Padding rows repeat the last sample (finite); their results are never used.
    for (Index i = n_; i < xt_.rows(); ++i) xt_.row(i) = x_.col(n_ - 1).transpose();
    const Eigen::VectorXd mean = x_ * w_ / total_weight_;
    for (Index i = 0; i < d_; ++i) {
      data_var_(i) =
          w_.dot((x_.row(i).transpose().array() - mean(i)).square().matrix()) / total_weight_;
    }
  }

  // Weighted k-means++ (greedy, 2 + log K candidates per centre), Lloyd, then one M-step on the
  // hard assignments.
  void InitKMeans(std::mt19937_64* rng) {
    Eigen::MatrixXd centres(d_, k_);
    Eigen::VectorXd closest(n_);
    Eigen::VectorXd candidate(n_);
    Eigen::VectorXd best(n_);
    const int trials = 2 + static_cast<int>(std::log(static_cast<double>(k_)));

    auto draw = [&](const Eigen::VectorXd& d2) -> Index {
      // Index with probability w_n d2_n / sum; falls back on w_n alone when every d2 is 0.
      double total = w_.dot(d2);
      const bool by_weight = !(total > 0.0);
      if (by_weight) total = total_weight_;
      const double target = Uniform01(rng) * total;
      double acc = 0.0;
      Index last = 0;
      for (Index i = 0; i < n_; ++i) {
        const double mass = by_weight ? w_(i) : w_(i) * d2(i);
        if (mass <= 0.0) continue;
        acc += mass;
        last = i;
        if (acc > target) return i;
      }
      return last;
    };

    const Index first = draw(Eigen::VectorXd::Ones(n_));
    centres.col(0) = x_.col(first);
    closest = (x_.colwise() - centres.col(0)).colwise().squaredNorm().transpose();
    for (int c = 1; c < k_; ++c) {
      ThrowIfCancelled(p_.cancel, "GMM fit");
      double best_pot = std::numeric_limits<double>::infinity();
      Index best_index = 0;
      for (int t = 0; t < trials; ++t) {
        const Index i = draw(closest);
        candidate =
            (x_.colwise() - x_.col(i)).colwise().squaredNorm().transpose().cwiseMin(closest);
        const double pot = w_.dot(candidate);
        if (pot < best_pot) {
          best_pot = pot;
          best_index = i;
          best.swap(candidate);
        }
      }
      centres.col(c) = x_.col(best_index);
      closest.swap(best);
    }

    // Lloyd iterations; distances as |c|^2 - 2 c.x (the |x|^2 term does not change the argmin).
    std::vector<int> label(n_, -1);
    Eigen::MatrixXd cross(k_, n_);
    Eigen::VectorXd centre_norm(k_);
    Eigen::VectorXd mass(k_);
    Eigen::VectorXd dist(n_);
    const Eigen::VectorXd x_norm = x_.colwise().squaredNorm().transpose();
    for (int it = 0; it <= p_.kmeans_iterations; ++it) {
      ThrowIfCancelled(p_.cancel, "GMM fit");
      cross.noalias() = centres.transpose() * x_;
      centre_norm = centres.colwise().squaredNorm().transpose();
      bool changed = false;
      for (Index i = 0; i < n_; ++i) {
        Index arg = 0;
        double dmin = std::numeric_limits<double>::infinity();
        for (Index c = 0; c < k_; ++c) {
          const double dc = centre_norm(c) - 2.0 * cross(c, i);
          if (dc < dmin) {
            dmin = dc;
            arg = c;
          }
        }
        dist(i) = std::max(0.0, dmin + x_norm(i));
        if (label[i] != arg) {
          label[i] = static_cast<int>(arg);
          changed = true;
        }
      }
      if (it == p_.kmeans_iterations || (!changed && it > 0)) break;
      centres.setZero();
      mass.setZero();
      for (Index i = 0; i < n_; ++i) {
        centres.col(label[i]) += w_(i) * x_.col(i);
        mass(label[i]) += w_(i);
      }
      for (Index c = 0; c < k_; ++c) {
        if (mass(c) > 0.0) {
          centres.col(c) /= mass(c);
          continue;
        }
        // Empty cluster: move it onto the sample farthest from its centre.
        Index far = 0;
        dist.maxCoeff(&far);
        centres.col(c) = x_.col(far);
        dist(far) = 0.0;
      }
    }

    resp_.setZero();
    for (Index i = 0; i < n_; ++i) resp_(i, label[i]) = w_(i);
    lse_ = -dist;  // "worst explained" = farthest from its centre, for reseeding
    MStep();
  }

  void InitFrom(const Gmm& g) {
    weights_ = g.weights();
    means_ = g.means();
    for (int k = 0; k < k_; ++k) {
      covs_[k] = g.covariances()[k];
      Factorise(k);
    }
  }

  GmmFitResult Run() {
    std::vector<double> history;
    history.reserve(p_.max_iterations + 1);
    double ll = EStep();
    history.push_back(ll);
    GmmFitStatus status = GmmFitStatus::kIterationCap;
    int iterations = 0;
    for (int it = 1; it <= p_.max_iterations; ++it) {
      ThrowIfCancelled(p_.cancel, "GMM fit");
      const bool reseeded = MStep();
      const double next = EStep();
      history.push_back(next);
      iterations = it;
      // A reseed may lower the likelihood on purpose, so it never counts as convergence.
      const bool converged = !reseeded && it >= p_.min_iterations && next - ll < p_.tolerance;
      ll = next;
      if (converged) {
        status = GmmFitStatus::kConverged;
        break;
      }
    }
    return GmmFitResult{Gmm(weights_, means_, covs_), status, iterations, ll, history, reseeds_};
  }

 private:
  // Responsibilities (times the sample weights) into resp_; returns the weighted mean
  // log-likelihood per sample and leaves log p(x_n) in lse_. Works on blocks of kBlock samples
  // with all K components at once, so the block and the Cholesky factors stay in L1.
  //
  // Pruning (only when responsibility_cutoff > 0): the partial sums of the forward substitution
  // are lower bounds of the Mahalanobis distance, so log w_k N(x | k) is bounded above after the
  // first few coordinates. Once that bound is more than prune_margin_ below the best component
  // found so far for every sample of the block, the component's responsibilities there are below
  // cutoff * 1e-4 and are set to exactly 0 without finishing the substitution. The block's best
  // component of the previous E-step goes first, so the reference is good from the start.
  double EStep() {
    Eigen::Map<Eigen::Array<double, kBlock, Eigen::Dynamic>> lp(block_logp_.data(), kBlock, k_);
    BlockArray best;
    BlockArray sum;
    BlockArray scale;
    double total = 0.0;
    for (Index n0 = 0, b = 0; n0 < n_; n0 += kBlock, ++b) {
      best.setConstant(kNegInf);
      unsigned char* active = &active_[static_cast<size_t>(b) * k_];
      const int first = block_best_[b];
      for (int step = 0; step < k_; ++step) {
        const int k = step == 0 ? first : (step <= first ? step - 1 : step);
        active[k] = BlockLogDensity(n0, k, best - prune_margin_, lp.col(k));
        if (active[k]) best = best.max(lp.col(k));
      }
      sum.setZero();
      double best_mid = kNegInf;
      for (int k = 0; k < k_; ++k) {
        if (!active[k]) continue;
        if (lp(kBlock / 2, k) > best_mid) {
          best_mid = lp(kBlock / 2, k);
          block_best_[b] = k;
        }
        lp.col(k) = (lp.col(k) - best).exp();
        sum += lp.col(k);
      }
      const Index valid = std::min<Index>(kBlock, n_ - n0);
      for (Index s = 0; s < valid; ++s) {
        const double log_p = best(s) + std::log(sum(s));
        lse_(n0 + s) = log_p;
        total += w_(n0 + s) * log_p;
        scale(s) = w_(n0 + s) / sum(s);
      }
      for (int k = 0; k < k_; ++k) {
        double* r = resp_.col(k).data() + n0;
        if (active[k]) {
          for (Index s = 0; s < valid; ++s) r[s] = lp(s, k) * scale(s);
        } else {
          for (Index s = 0; s < valid; ++s) r[s] = 0.0;
        }
      }
    }
    return total / total_weight_;
  }

  // log w_k N(x_n | k) for samples n0 .. n0 + kBlock - 1 into out: a forward substitution with
  // L_k vectorised across the block (reads the transposed, padded data). Returns false, leaving
  // out undefined, if the bound fell below `floor` for the whole block at a checkpoint.
  template <typename Out>
  bool BlockLogDensity(Index n0, int k, const BlockArray& floor, Out out) {
    const double* l = llt_[k].matrixLLT().data();
    const double* mu = permuted_means_.col(k).data();
    const double* inv_diag = inv_diag_.col(k).data();
    const int* perm = perm_.col(k).data();
    const double c = log_norm_(k);
    const Index ld = xt_.rows();
    // c - maha / 2 < floor  <=>  maha > limit.
    const BlockArray limit = 2.0 * (c - floor);
    BlockArray maha = BlockArray::Zero();
    for (Index i = 0; i < d_; ++i) {
      BlockArray acc = Eigen::Map<const BlockArray>(xt_.data() + perm[i] * ld + n0) - mu[i];
      for (Index j = 0; j < i; ++j) acc -= l[j * d_ + i] * block_z_.col(j);
      block_z_.col(i) = acc * inv_diag[i];
      maha += block_z_.col(i).square();
      if (prune_ && i + 1 < d_ && (maha - limit).minCoeff() > 0.0) return false;
    }
    out = c - 0.5 * maha;
    return true;
  }

  // Weighted ML update from resp_ with the covariance floor; reseeds collapsed components.
  // Returns true if it reseeded one.
  bool MStep() {
    std::vector<int>& collapsed = collapsed_;
    collapsed.clear();
    for (int k = 0; k < k_; ++k) {
      const bool can_reseed = reseeds_ + static_cast<int>(collapsed.size()) < p_.max_reseeds;
      UpdateComponent(k);
      if (nk_(k) < p_.min_component_weight * total_weight_ && can_reseed) collapsed.push_back(k);
    }
    if (!collapsed.empty()) Reseed(collapsed);
    weights_ = (nk_.array() + mass_guard_).matrix();
    weights_ /= weights_.sum();
    for (int k = 0; k < k_; ++k) Factorise(k);
    return !collapsed.empty();
  }

  // Mass nk_(k), mean and floored covariance of component k from the samples whose
  // responsibility passes the cutoff (only blocks the E-step kept for k are visited):
  // mu = sum r x / nk, Sigma = sum r (x - mu)(x - mu)^T / nk + floor I.
  void UpdateComponent(int k) {
    const double* r = resp_.col(k).data();
    Index m = 0;
    double mass = 0.0;
    for (Index n0 = 0, b = 0; n0 < n_; n0 += kBlock, ++b) {
      if (!active_[static_cast<size_t>(b) * k_ + k]) continue;
      const Index stop = std::min<Index>(n0 + kBlock, n_);
      for (Index i = n0; i < stop; ++i) {
        // Branch-free: which samples pass is data dependent and mispredicts.
        const bool pass = r[i] > p_.responsibility_cutoff * w_(i);
        picked_[m] = static_cast<int>(i);
        m += pass;
        mass += pass ? r[i] : 0.0;
      }
    }
    nk_(k) = mass;
    mean_acc_.setZero();
    for (Index j = 0; j < m; ++j) mean_acc_ += r[picked_[j]] * x_.col(picked_[j]);
    means_.col(k) = mean_acc_ / (mass + mass_guard_);
    for (Index j = 0; j < m; ++j) {
      const int i = picked_[j];
      gathered_.col(j) = (x_.col(i) - means_.col(k)) * std::sqrt(r[i]);
    }
    Eigen::MatrixXd& s = covs_[k];
    s.setZero();
    s.selfadjointView<Eigen::Lower>().rankUpdate(gathered_.leftCols(m));
    for (Index j = 0; j < d_; ++j) {
      for (Index i = j + 1; i < d_; ++i) s(j, i) = s(i, j);
    }
    s /= mass + mass_guard_;
    s.diagonal().array() += p_.covariance_floor;
  }

  // Puts each collapsed component on a distinct worst-explained sample (lowest lse_), with the
  // mixture's average covariance of the healthy components and an average share of the weight.
  void Reseed(const std::vector<int>& collapsed) {
    Eigen::MatrixXd average = Eigen::MatrixXd::Zero(d_, d_);
    double healthy = 0.0;
    for (int k = 0; k < k_; ++k) {
      if (std::find(collapsed.begin(), collapsed.end(), k) != collapsed.end()) continue;
      average += nk_(k) * covs_[k];
      healthy += nk_(k);
    }
    if (!(healthy > 0.0)) {
      // Every component collapsed at once: the data's spread is beyond double precision.
      throw std::invalid_argument(
          "FitGmm: every mixture component collapsed; the samples' magnitudes (or their spread) "
          "are too large for double precision");
    }
    average /= healthy;
    std::vector<bool> used(n_, false);
    for (int k : collapsed) {
      Index worst = -1;
      for (Index i = 0; i < n_; ++i) {
        if (!used[i] && (worst < 0 || lse_(i) < lse_(worst))) worst = i;
      }
      FORESIGHT_DEMAND(worst >= 0);
      used[worst] = true;
      means_.col(k) = x_.col(worst);
      covs_[k] = average;
      nk_(k) = total_weight_ / k_;
      ++reseeds_;
    }
  }

  // Cholesky factor and log normaliser of component k; if rounding made the floored covariance
  // indefinite, adds growing jitter. The factor is of the covariance with its dimensions
  // reordered, most discriminative first (data variance / component variance, descending): the
  // Mahalanobis distance does not depend on the order, but the E-step's pruning bounds, which
  // are partial sums over the leading dimensions, get tight sooner.
  void Factorise(int k) {
    int* perm = perm_.col(k).data();
    std::iota(perm, perm + d_, 0);
    const Eigen::MatrixXd& s = covs_[k];
    std::stable_sort(perm, perm + d_,
                     [&](int a, int b) { return data_var_(a) * s(b, b) > data_var_(b) * s(a, a); });
    double jitter = std::max(p_.covariance_floor, 1e-12 * s.diagonal().mean());
    for (int attempt = 0;; ++attempt) {
      for (Index j = 0; j < d_; ++j) {
        for (Index i = 0; i < d_; ++i) permuted_(i, j) = s(perm[i], perm[j]);
      }
      llt_[k].compute(permuted_);
      if (llt_[k].info() == Eigen::Success || attempt == 30) break;
      covs_[k].diagonal().array() += jitter;
      jitter *= 10.0;
    }
    FORESIGHT_DEMAND(llt_[k].info() == Eigen::Success);
    inv_diag_.col(k) = llt_[k].matrixLLT().diagonal().cwiseInverse();
    for (Index i = 0; i < d_; ++i) permuted_means_(i, k) = means_(perm[i], k);
    log_norm_(k) = std::log(weights_(k)) - 0.5 * static_cast<double>(d_) * kLog2Pi -
                   HalfLogDet(llt_[k].matrixLLT());
  }

  const Eigen::MatrixXd& x_;
  const Eigen::VectorXd& w_;
  const Index d_;
  const Index n_;
  const int k_;
  const GmmFitParams& p_;
  const double total_weight_;
  const double mass_guard_;
  int reseeds_ = 0;

  Eigen::VectorXd weights_;
  Eigen::MatrixXd means_;
  std::vector<Eigen::MatrixXd> covs_;
  std::vector<Eigen::LLT<Eigen::MatrixXd>> llt_;
  Eigen::VectorXd log_norm_;  // log w_k + log normaliser of component k
  Eigen::VectorXd nk_;

  Eigen::MatrixXd resp_;            // N x K: w_n r_nk
  Eigen::MatrixXd gathered_;        // D x N scratch
  Eigen::VectorXd lse_;             // N: log p(x_n)
  Eigen::MatrixXd xt_;              // padded N' x D: the data transposed, N' a multiple of kBlock
  Eigen::MatrixXd inv_diag_;        // D x K: 1 / L_k(i, i)
  Eigen::VectorXd data_var_;        // D: weighted variance of each data dimension
  Eigen::MatrixXi perm_;            // D x K: component k's dimension order in its Cholesky factor
  Eigen::MatrixXd permuted_means_;  // D x K: means in that order
  Eigen::MatrixXd permuted_;        // D x D scratch
  std::vector<double> block_logp_;  // kBlock x K scratch
  Eigen::Array<double, kBlock, Eigen::Dynamic> block_z_;  // kBlock x D scratch
  std::vector<int> block_best_;        // per block: the best component of the previous E-step
  std::vector<unsigned char> active_;  // blocks x K: 1 where the E-step kept component k
  std::vector<int> picked_;            // M-step scratch: samples that pass the cutoff
  std::vector<int> collapsed_;         // M-step scratch
  Eigen::VectorXd mean_acc_;           // M-step scratch, size D
  bool prune_;
  double prune_margin_;
};

}  // namespace

GmmFitResult FitGmm(const Eigen::Ref<const Eigen::MatrixXd>& data,
                    const Eigen::Ref<const Eigen::VectorXd>& weights, const GmmFitParams& params) {
  ValidateParams(params, true);
  ValidateMinWeight(params, params.components);
  const Index positive = ValidateData(data, weights, "FitGmm");
  if (params.components > positive) {
    throw std::invalid_argument("FitGmm: K = " + Str(params.components) + " components but only " +
                                Str(positive) + " samples with a positive weight");
  }
  const PreparedData prepared = Prepare(data, weights, params.deduplicate);
  if (params.components > prepared.x.cols()) {
    throw std::invalid_argument("FitGmm: K = " + Str(params.components) + " components but only " +
                                Str(prepared.x.cols()) + " distinct samples");
  }
  std::mt19937_64 rng(params.seed);
  std::optional<GmmFitResult> best;
  for (int r = 0; r < params.restarts; ++r) {
    EmFitter fitter(prepared.x, prepared.w, params.components, params);
    fitter.InitKMeans(&rng);
    GmmFitResult fit = fitter.Run();
    if (!best || fit.mean_log_likelihood > best->mean_log_likelihood) best = std::move(fit);
  }
  return std::move(*best);
}

GmmFitResult FitGmm(const Eigen::Ref<const Eigen::MatrixXd>& data, const GmmFitParams& params) {
  return FitGmm(data, Eigen::VectorXd::Ones(data.cols()), params);
}

GmmFitResult RefineGmm(const Gmm& initial, const Eigen::Ref<const Eigen::MatrixXd>& data,
                       const Eigen::Ref<const Eigen::VectorXd>& weights,
                       const GmmFitParams& params) {
  ValidateParams(params, false);
  ValidateMinWeight(params, initial.components());
  ValidateData(data, weights, "RefineGmm");
  if (initial.dim() != data.rows()) {
    throw std::invalid_argument("RefineGmm: initial model has dimension " + Str(initial.dim()) +
                                ", data have " + Str(data.rows()) + " rows");
  }
  const PreparedData prepared = Prepare(data, weights, params.deduplicate);
  EmFitter fitter(prepared.x, prepared.w, initial.components(), params);
  fitter.InitFrom(initial);
  return fitter.Run();
}

}  // namespace foresight::prediction
