#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/prediction/gmm.h"

namespace foresight::prediction {

// The GMR answer at a set of query inputs: the conditional mixture p(y | x) summarised by its
// mean and covariance at each query.
struct GmrPrediction {
  // E[y | x], rows = output dims (Gmr::output_dims() order), cols = query points.
  Eigen::MatrixXd mean;
  // Cov[y | x] by the law of total covariance,
  // sum_i h_i(x) (Sigma_i^cond + mu_i(x) mu_i(x)^T) - E[y | x] E[y | x]^T; one O x O matrix per
  // query point.
  std::vector<Eigen::MatrixXd> covariances;
};

// Gaussian mixture regression: conditions a joint GMM over [inputs, outputs] on its input
// dimensions (e.g. {0} = time). Immutable; the constructor precomputes each component's
// regression gain Sigma_oi Sigma_ii^-1 and conditional covariance, so Predict is cheap.
// Responsibilities h_i(x) are computed in the log domain (log-sum-exp normalised).
class Gmr {
 public:
  // input_dims: dimensions of `joint` to condition on, in the order the query rows use; unique,
  // in [0, D), and leaving at least one output. The outputs are the remaining dimensions in
  // increasing order. Throws std::invalid_argument otherwise.
  Gmr(const Gmm& joint, const std::vector<int>& input_dims);

  const std::vector<int>& input_dims() const { return input_dims_; }
  const std::vector<int>& output_dims() const { return output_dims_; }
  // The joint's marginal over the input dims (what the responsibilities come from).
  const Gmm& input_marginal() const { return input_marginal_; }

  // Conditional mean and covariance at each query. inputs: rows = input dims (input_dims()
  // order), cols = query points (a 1 x M row for time). Throws std::invalid_argument for a wrong
  // row count or a non-finite input.
  [[nodiscard]] GmrPrediction Predict(const Eigen::Ref<const Eigen::MatrixXd>& inputs) const;

  // Only the conditional means (rows = output dims, cols = query points); throws like Predict.
  [[nodiscard]] Eigen::MatrixXd PredictMean(const Eigen::Ref<const Eigen::MatrixXd>& inputs) const;

  // Responsibilities h_i(x): rows = components, cols = query points, each column sums to 1.
  // Throws like Predict.
  [[nodiscard]] Eigen::MatrixXd Responsibilities(
      const Eigen::Ref<const Eigen::MatrixXd>& inputs) const;

 private:
  // Per-component conditional means mu_i(x) at every query: K matrices of O x M.
  std::vector<Eigen::MatrixXd> ComponentMeans(
      const Eigen::Ref<const Eigen::MatrixXd>& inputs) const;

  std::vector<int> input_dims_;
  std::vector<int> output_dims_;
  Gmm input_marginal_;
  Eigen::MatrixXd output_means_;                   // O x K
  std::vector<Eigen::MatrixXd> gains_;             // K of O x I: Sigma_oi Sigma_ii^-1
  std::vector<Eigen::MatrixXd> conditional_covs_;  // K of O x O: Sigma_oo - gain Sigma_io
};

// One-shot Gmr(joint, input_dims).Predict(inputs); throws like both.
[[nodiscard]] GmrPrediction Regress(const Gmm& joint, const std::vector<int>& input_dims,
                                    const Eigen::Ref<const Eigen::MatrixXd>& inputs);

}  // namespace foresight::prediction
