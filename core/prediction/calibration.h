#pragma once

#include <vector>

#include <Eigen/Core>

namespace foresight::prediction {

// How raw per-class scores become a calibrated posterior over classes.
//
// The raw score of class c after n distinct postures is a log-likelihood S_c (nats) that grows
// roughly linearly with n while consecutive postures are strongly correlated, so softmax(S) is
// wildly overconfident. The calibrated posterior is
//   p_c = (1 - uniform_mix) softmax_c( S_c * exp(log_scale) / n^count_exponent ) + uniform_mix / C,
// a temperature that depends only on n (the number of distinct postures seen, which a live
// stream knows), never on the motion's unknown total length.
// With calibrated == false the posterior is the plain Bayes softmax(S) (log_scale 0, exponent 0).
struct Calibration {
  // False: an uncalibrated model (plain softmax of the summed log-likelihoods).
  bool calibrated = false;
  // log of the score multiplier at n = 1, dimensionless.
  double log_scale = 0.0;
  // How the temperature grows with the number of distinct postures n, dimensionless, in [-2, 2].
  double count_exponent = 0.0;
  // Weight of the uniform distribution mixed in, in [0, 1): bounds the penalty of a confident
  // error, so one bad fold does not force a high temperature on every prediction.
  double uniform_mix = 0.0;
  // Mean negative log-likelihood (nats) of the true class on the data it was fitted on.
  double fitted_nll = 0.0;
  // Number of (scores, label) samples it was fitted on.
  int fitted_samples = 0;
};

// Posterior over classes (size C, sums to 1) from raw scores (size C, finite or -inf, at least
// one finite) after `distinct_postures` >= 1 postures. Computed with log-sum-exp.
// Throws std::invalid_argument for an empty score vector, NaN or +inf scores, all -inf scores or
// distinct_postures < 1.
[[nodiscard]] Eigen::VectorXd CalibratedPosterior(const Calibration& calibration,
                                                  const Eigen::Ref<const Eigen::VectorXd>& scores,
                                                  int distinct_postures);

// One calibration sample: the raw scores of a (held-out) prefix, how many distinct postures it
// held, and its true class.
struct CalibrationSample {
  Eigen::VectorXd scores;
  int distinct_postures = 1;
  int label = 0;
};

// Fits log_scale, count_exponent and uniform_mix (over a fixed grid) by minimising the mean negative log-likelihood of the true
// class over `samples` (scores from leave-one-out folds, so that they are out-of-sample).
// Deterministic (Nelder-Mead from a fixed start, then a fine coordinate polish).
// Throws std::invalid_argument for no samples, mismatched score sizes, a label outside
// [0, C) or a sample Calibration would reject.
[[nodiscard]] Calibration FitCalibration(const std::vector<CalibrationSample>& samples);

// Mean negative log-likelihood (nats) of the true class under `calibration`; throws like
// FitCalibration.
[[nodiscard]] double CalibrationNll(const Calibration& calibration,
                                    const std::vector<CalibrationSample>& samples);

}  // namespace foresight::prediction
