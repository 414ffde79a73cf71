#include "core/prediction/gmr.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace foresight::prediction {
namespace {

using Eigen::Index;

// The input dims after checking that they leave at least one output (Marginal checks the rest).
const std::vector<int>& CheckLeavesOutput(const Gmm& joint, const std::vector<int>& input_dims) {
  if (input_dims.size() >= static_cast<size_t>(joint.dim())) {
    throw std::invalid_argument("Gmr: " + std::to_string(input_dims.size()) +
                                " input dims leave no output of a " + std::to_string(joint.dim()) +
                                "-D model");
  }
  return input_dims;
}

}  // namespace

Gmr::Gmr(const Gmm& joint, const std::vector<int>& input_dims)
    : input_dims_(CheckLeavesOutput(joint, input_dims)),
      input_marginal_(joint.Marginal(input_dims_)) {
  std::vector<bool> is_input(joint.dim(), false);
  for (int i : input_dims_) is_input[i] = true;
  for (int i = 0; i < joint.dim(); ++i) {
    if (!is_input[i]) output_dims_.push_back(i);
  }
  const Index ni = static_cast<Index>(input_dims_.size());
  const Index no = static_cast<Index>(output_dims_.size());
  const int k_count = joint.components();
  output_means_.resize(no, k_count);
  gains_.resize(k_count);
  conditional_covs_.resize(k_count);
  Eigen::MatrixXd sigma_io(ni, no);
  Eigen::MatrixXd sigma_oo(no, no);
  for (int k = 0; k < k_count; ++k) {
    const Eigen::MatrixXd& s = joint.covariances()[k];
    for (Index o = 0; o < no; ++o) {
      output_means_(o, k) = joint.means()(output_dims_[o], k);
      for (Index i = 0; i < ni; ++i) sigma_io(i, o) = s(input_dims_[i], output_dims_[o]);
      for (Index p = 0; p < no; ++p) sigma_oo(o, p) = s(output_dims_[o], output_dims_[p]);
    }
    // With Sigma_ii = L L^T and B = L^-1 Sigma_io: gain = B^T L^-1, Sigma^cond = Sigma_oo - B^T B.
    const Eigen::MatrixXd& l = input_marginal_.cholesky(k);
    Eigen::MatrixXd b = l.triangularView<Eigen::Lower>().solve(sigma_io);
    Eigen::MatrixXd gain_t = l.transpose().triangularView<Eigen::Upper>().solve(b);
    gains_[k] = gain_t.transpose();
    Eigen::MatrixXd cond = sigma_oo;
    cond.noalias() -= b.transpose() * b;
    conditional_covs_[k] = 0.5 * (cond + cond.transpose());
  }
}

Eigen::MatrixXd Gmr::Responsibilities(const Eigen::Ref<const Eigen::MatrixXd>& inputs) const {
  if (inputs.rows() != static_cast<Index>(input_dims_.size())) {
    throw std::invalid_argument("Gmr: inputs have " + std::to_string(inputs.rows()) +
                                " rows, expected " + std::to_string(input_dims_.size()) +
                                " (one per input dim)");
  }
  // ComponentLogDensities checks finiteness.
  Eigen::MatrixXd h = input_marginal_.ComponentLogDensities(inputs);
  for (Index j = 0; j < h.cols(); ++j) {
    const double m = h.col(j).maxCoeff();
    h.col(j) = (h.col(j).array() - m).exp().matrix();
    h.col(j) /= h.col(j).sum();
  }
  return h;
}

std::vector<Eigen::MatrixXd> Gmr::ComponentMeans(
    const Eigen::Ref<const Eigen::MatrixXd>& inputs) const {
  std::vector<Eigen::MatrixXd> mu(gains_.size());
  for (size_t k = 0; k < gains_.size(); ++k) {
    const Eigen::MatrixXd centred =
        inputs.colwise() - input_marginal_.means().col(static_cast<Index>(k));
    mu[k] = gains_[k] * centred;
    mu[k].colwise() += output_means_.col(static_cast<Index>(k));
  }
  return mu;
}

Eigen::MatrixXd Gmr::PredictMean(const Eigen::Ref<const Eigen::MatrixXd>& inputs) const {
  const Eigen::MatrixXd h = Responsibilities(inputs);
  const std::vector<Eigen::MatrixXd> mu = ComponentMeans(inputs);
  Eigen::MatrixXd mean =
      Eigen::MatrixXd::Zero(static_cast<Index>(output_dims_.size()), inputs.cols());
  for (size_t k = 0; k < mu.size(); ++k) {
    mean += (mu[k].array().rowwise() * h.row(static_cast<Index>(k)).array()).matrix();
  }
  return mean;
}

GmrPrediction Gmr::Predict(const Eigen::Ref<const Eigen::MatrixXd>& inputs) const {
  const Eigen::MatrixXd h = Responsibilities(inputs);
  const std::vector<Eigen::MatrixXd> mu = ComponentMeans(inputs);
  const Index no = static_cast<Index>(output_dims_.size());
  const Index k_count = static_cast<Index>(mu.size());
  GmrPrediction out;
  out.mean = Eigen::MatrixXd::Zero(no, inputs.cols());
  for (Index k = 0; k < k_count; ++k) {
    out.mean += (mu[k].array().rowwise() * h.row(k).array()).matrix();
  }
  // sum_i h_i (Sigma_i^cond + mu_i mu_i^T) - mu mu^T, evaluated in the centred form
  // sum_i h_i Sigma_i^cond + sum_i h_i (mu_i - mu)(mu_i - mu)^T to avoid cancellation.
  out.covariances.resize(inputs.cols());
  Eigen::MatrixXd spread(no, k_count);
  for (Index j = 0; j < inputs.cols(); ++j) {
    Eigen::MatrixXd& cov = out.covariances[j];
    cov = Eigen::MatrixXd::Zero(no, no);
    for (Index k = 0; k < k_count; ++k) {
      cov += h(k, j) * conditional_covs_[k];
      spread.col(k) = (mu[k].col(j) - out.mean.col(j)) * std::sqrt(h(k, j));
    }
    cov.selfadjointView<Eigen::Lower>().rankUpdate(spread);
    for (Index c = 0; c < no; ++c) {
      for (Index r = c + 1; r < no; ++r) cov(c, r) = cov(r, c);
    }
  }
  return out;
}

GmrPrediction Regress(const Gmm& joint, const std::vector<int>& input_dims,
                      const Eigen::Ref<const Eigen::MatrixXd>& inputs) {
  return Gmr(joint, input_dims).Predict(inputs);
}

}  // namespace foresight::prediction
