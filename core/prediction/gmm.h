#pragma once

#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <vector>

namespace foresight::prediction {

// A Gaussian mixture model over R^D with full covariances. Immutable after construction: the
// constructor validates the parameters and precomputes what every density evaluation needs
// (Cholesky factors and log normalisers), so one instance can be shared between threads.
//
// Shapes: weights K, means D x K (cols = components), covariances K matrices of D x D.
// Units: whatever the data were in; densities are per unit volume of those units.
class Gmm {
 public:
  // Builds a mixture from its parameters. The weights must be finite, >= 0 and sum to 1 within
  // 1e-6 (they are then rescaled to sum to 1 exactly); every covariance must be finite, symmetric
  // (|S_ij - S_ji| <= 1e-9 max|S|; it is stored symmetrised) and positive definite.
  // Throws std::invalid_argument naming the offending component and values for any violation,
  // for K = 0, D = 0 or mismatched sizes.
  Gmm(Eigen::VectorXd weights, Eigen::MatrixXd means, std::vector<Eigen::MatrixXd> covariances);

  // Dimension D of the samples.
  int dim() const { return static_cast<int>(means_.rows()); }
  // Number of components K.
  int components() const { return static_cast<int>(means_.cols()); }
  // Mixing weights, size K, summing to 1.
  const Eigen::VectorXd& weights() const { return weights_; }
  // Component means, D x K (cols = components).
  const Eigen::MatrixXd& means() const { return means_; }
  // Component covariances, K matrices of D x D (exactly symmetric).
  const std::vector<Eigen::MatrixXd>& covariances() const { return covariances_; }
  // Lower Cholesky factor L of covariance k (Sigma_k = L L^T), D x D. Requires 0 <= k < K.
  const Eigen::MatrixXd& cholesky(int k) const { return cholesky_[k]; }
  // log of the Gaussian normaliser of each component, -D/2 log(2 pi) - 1/2 log det Sigma_k; size K.
  const Eigen::VectorXd& log_normalizers() const { return log_normalizers_; }

  // log p(x) of one sample x (size D). Does not allocate for D <= 64.
  // Throws std::invalid_argument if x has the wrong size or a non-finite entry.
  [[nodiscard]] double LogDensity(const Eigen::Ref<const Eigen::VectorXd>& x) const;

  // log p(x_n) for every column of x (D x N); returns size N.
  // Throws std::invalid_argument if x has the wrong number of rows or a non-finite entry.
  [[nodiscard]] Eigen::VectorXd LogDensities(const Eigen::Ref<const Eigen::MatrixXd>& x) const;

  // log(w_k) + log N(x_n | mu_k, Sigma_k) for every component and column of x (D x N); returns
  // K x N (rows = components, cols = samples). Log-sum-exp down a column gives LogDensities;
  // normalising a column gives the responsibilities. Throws like LogDensities.
  [[nodiscard]] Eigen::MatrixXd ComponentLogDensities(
      const Eigen::Ref<const Eigen::MatrixXd>& x) const;

  // The marginal mixture over the listed dimensions, in the listed order (e.g. {1..12} drops a
  // leading time dimension). Throws std::invalid_argument for an empty list, an index outside
  // [0, D) or a repeated index.
  [[nodiscard]] Gmm Marginal(const std::vector<int>& dims) const;

 private:
  Eigen::VectorXd weights_;
  Eigen::VectorXd log_weights_;
  Eigen::MatrixXd means_;
  std::vector<Eigen::MatrixXd> covariances_;
  std::vector<Eigen::MatrixXd> cholesky_;
  Eigen::VectorXd log_normalizers_;
};

// How FitGmm runs EM. Validated once at the start of FitGmm / RefineGmm.
struct GmmFitParams {
  // Number of mixture components K, >= 1 (the paper uses 20).
  int components = 20;
  // EM iteration cap (M-steps), >= 1.
  int max_iterations = 200;
  // Iterations always run before the convergence test applies, >= 0 and <= max_iterations.
  int min_iterations = 5;
  // Stop when one iteration raises the mean log-likelihood per sample by less than this, nats
  // per sample, >= 0 (sklearn's value; docs/results.md, "EM convergence and restarts").
  double tolerance = 1e-3;
  // Added to the diagonal of every covariance in every M-step, squared data units, > 0. 1e-5 is
  // the authors' value (radians and metres); sklearn's peer run uses reg_covar 1e-4.
  double covariance_floor = 1e-5;
  // Lloyd iterations after k-means++ seeding, >= 0 (stops early once assignments are stable).
  int kmeans_iterations = 10;
  // A component whose mixing weight drops below this (fraction of the total sample weight,
  // in [0, 1/K)) has collapsed and is reseeded on the worst-explained sample.
  double min_component_weight = 1e-3;
  // Cap on reseeds over one fit, >= 0; past it, collapsed components are kept as they are.
  int max_reseeds = 20;
  // Responsibilities below this are treated as exactly zero in the M-step (a sparse M-step:
  // components localised in time see a fraction of the samples), in [0, 1e-6]. 0 = exact EM.
  double responsibility_cutoff = 1e-12;
  // Collapse bitwise-identical samples into one weighted sample before fitting (the same EM on
  // fewer columns; also makes the fit independent of how duplicates are spread in the data).
  bool deduplicate = true;
  // Seed of the std::mt19937_64 that drives k-means++; the same seed gives the same fit.
  std::uint64_t seed = 0;
  // FitGmm runs EM from this many k-means++ seedings (drawn one after the other from the one
  // generator, so 1 is the single fit of `seed`) and keeps the fit of the highest mean
  // log-likelihood, >= 1 (sklearn's n_init). RefineGmm ignores it. 3 gain about the seed noise
  // (docs/results.md, "EM convergence and restarts"), so the default stays 1.
  int restarts = 1;
  // Polled before every EM iteration and k-means pass; when it reads true the fit throws
  // foresight::Cancelled (a server's call that ended). Not owned; null = never.
  const std::atomic<bool>* cancel = nullptr;
};

// Why EM stopped.
enum class GmmFitStatus {
  kConverged,     // the gain in mean log-likelihood fell below GmmFitParams::tolerance
  kIterationCap,  // max_iterations M-steps ran first
};

// The outcome of FitGmm / RefineGmm.
struct GmmFitResult {
  // The fitted mixture (the one whose log-likelihood is the last entry of `history`).
  Gmm gmm;
  GmmFitStatus status = GmmFitStatus::kIterationCap;
  // M-steps performed (history.size() - 1).
  int iterations = 0;
  // Weighted mean log-likelihood per sample of `gmm` on the data, sum_n w_n log p(x_n) / sum w.
  double mean_log_likelihood = 0.0;
  // Mean log-likelihood per sample after 0, 1, ..., iterations M-steps (entry 0: the k-means
  // initialisation, or the initial model of RefineGmm). EM never lowers it; the covariance
  // floor (which makes the M-step not quite the maximiser) can make it dip by O(floor) per sample
  // near the fixed point, which counts as convergence.
  std::vector<double> history;
  // Components reseeded after collapsing (0 in a healthy fit).
  int reseeded_components = 0;
};

// Fits a K-component full-covariance GMM to data (D x N, cols = samples) by EM: weighted
// k-means++ seeding from params.seed, a few Lloyd iterations, then EM in the log domain with the
// covariance floor, reseeding of collapsed components, and the gain / cap stopping rule.
// `weights` (size N, finite, >= 0, positive sum) are frequency weights: a column of weight c fits
// exactly like c copies of it (see DeduplicateColumns). Single-threaded, thread-safe.
// Throws std::invalid_argument (with the offending values) for D = 0, N = 0, a non-finite datum,
// a wrong-sized / negative / non-finite / all-zero weight vector, K greater than the number of
// positively weighted samples, or invalid params.
[[nodiscard]] GmmFitResult FitGmm(const Eigen::Ref<const Eigen::MatrixXd>& data,
                                  const Eigen::Ref<const Eigen::VectorXd>& weights,
                                  const GmmFitParams& params = {});
// The same with every weight 1.
[[nodiscard]] GmmFitResult FitGmm(const Eigen::Ref<const Eigen::MatrixXd>& data,
                                  const GmmFitParams& params = {});

// Runs EM from `initial` instead of k-means (a warm start, e.g. refitting a leave-one-out fold
// from the full model). params.components and params.kmeans_iterations are ignored; K is
// initial.components(). Throws like FitGmm, and if initial.dim() != data.rows().
[[nodiscard]] GmmFitResult RefineGmm(const Gmm& initial,
                                     const Eigen::Ref<const Eigen::MatrixXd>& data,
                                     const Eigen::Ref<const Eigen::VectorXd>& weights,
                                     const GmmFitParams& params = {});

// Exact-duplicate columns of a data matrix collapsed into weighted samples.
struct UniqueColumns {
  // The distinct columns, D x U, in order of first occurrence.
  Eigen::MatrixXd data;
  // How many times each distinct column occurs, size U (sums to N).
  Eigen::VectorXd counts;
  // For every original column n, the index in `data` of its value; size N.
  std::vector<int> index;
};

// Collapses equal columns of data (D x N) into (unique data, counts): FitGmm(unique.data,
// unique.counts) fits the same model as FitGmm(data) on fewer samples. (+0.0 and -0.0 count as
// equal.) Throws std::invalid_argument for a non-finite entry.
[[nodiscard]] UniqueColumns DeduplicateColumns(const Eigen::Ref<const Eigen::MatrixXd>& data);

}  // namespace foresight::prediction
