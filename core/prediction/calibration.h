#pragma once

#include <Eigen/Core>
#include <vector>

namespace foresight::prediction {

// How raw per-class scores become a calibrated posterior over classes.
//
// The raw score of class c after n distinct postures is a log-likelihood S_c (nats) that grows
// roughly linearly with n while consecutive postures are strongly correlated, so softmax(S) is
// wildly overconfident. The calibrated posterior is
//   p_c = (1 - e(n)) softmax_c( S_c * a(n) ) + e(n) / C,
// a score multiplier (inverse temperature) a(n) that depends only on n (the number of distinct
// postures seen, which a live stream knows), never on the motion's unknown total length:
// * with knots (knot_postures non-empty): a(n) and e(n) are piecewise linear in log n through
//   (knot_postures[j], knot_scales[j]) and (knot_postures[j], knot_mixes[j]) and constant beyond
//   the first and last knot (e(n) = uniform_mix when knot_mixes is empty);
// * without knots (the power-law form): a(n) = exp(log_scale) / n^count_exponent,
//   e(n) = uniform_mix.
// A mix that depends on n lets a short prefix be mostly uniform yet rank the classes, and a
// long one be sharp.
// With calibrated == false the posterior is the plain Bayes softmax(S) (a = 1, no mix).
//
// The knot coordinate n is the calibration's `key`: the distinct postures seen, or the motion's
// progress measured by how far the person has moved from the first posture
// (MotionClassifier::progress(), in nominal postures), which does not grow when the same motion
// is performed more slowly.
enum class CalibrationKey {
  kDistinctPostures,  // n = distinct postures seen
  kProgress,          // n = MotionClassifier::progress()
};

struct Calibration {
  // False: an uncalibrated model (plain softmax of the summed log-likelihoods).
  bool calibrated = false;
  // What the knot coordinate n counts.
  CalibrationKey key = CalibrationKey::kDistinctPostures;
  // Power-law form (used when knot_postures is empty): log of the score multiplier at n = 1,
  // dimensionless.
  double log_scale = 0.0;
  // Power-law form: how the temperature grows with n, dimensionless, in [-2, 2].
  double count_exponent = 0.0;
  // Weight of the uniform distribution mixed in, in [0, 1): bounds the penalty of a confident
  // error, so one bad fold does not force a high temperature on every prediction.
  double uniform_mix = 0.0;
  // Piecewise form: knot coordinates (distinct postures or progress, see key), increasing, >= 1.
  std::vector<double> knot_postures;
  // Piecewise form: score multiplier at each knot, >= 0, same size as knot_postures.
  std::vector<double> knot_scales;
  // Piecewise form: uniform mix at each knot, in [0, 1), same size as knot_postures or empty.
  std::vector<double> knot_mixes;
  // Mean negative log-likelihood (nats) of the true class on the data it was fitted on.
  double fitted_nll = 0.0;
  // Number of (scores, label) samples it was fitted on.
  int fitted_samples = 0;
};

// The score multiplier a(n) of `calibration` at knot coordinate n >= 1 (its key: distinct
// postures or progress; 1 when not calibrated). Throws std::invalid_argument for n < 1 or NaN,
// or knots of different sizes, not increasing, below 1, with a negative or non-finite scale or
// a mix outside [0, 1).
[[nodiscard]] double CalibrationScale(const Calibration& calibration, double n);
// The uniform mix e(n) (0 when not calibrated); throws like CalibrationScale.
[[nodiscard]] double CalibrationMix(const Calibration& calibration, double n);

// Posterior over classes (size C, sums to 1) from raw scores (size C, finite or -inf, at least
// one finite) at knot coordinate n >= 1 (the calibration's key). Computed with log-sum-exp.
// Throws std::invalid_argument for an empty score vector, NaN or +inf scores, all -inf scores or
// n < 1.
[[nodiscard]] Eigen::VectorXd CalibratedPosterior(const Calibration& calibration,
                                                  const Eigen::Ref<const Eigen::VectorXd>& scores,
                                                  double n);

// One calibration sample: the raw scores of a (held-out) prefix, its knot coordinate (distinct
// postures or progress, whichever the fit is keyed on, >= 1), and its true class.
struct CalibrationSample {
  Eigen::VectorXd scores;
  double distinct_postures = 1.0;
  int label = 0;
};

// What a calibration fit minimises over its samples.
enum class CalibrationLoss {
  // The multi-class Brier score sum_c (p_c - [c = true])^2: bounded, so the few prefixes that
  // look confidently like another class (a person starting a motion the way another class
  // does) cost at most 2 each; the fit keeps the temperature sharp and hedges with the uniform
  // mix. On the recordings' leave-one-out folds it gives a lower held-out ECE than the log
  // loss, and on iros8 a lower held-out negative log-likelihood as well.
  kBrier,
  // The negative log-likelihood of the true class: a confident error costs more the sharper
  // the softmax, without bound, so those few soften the temperature for every prefix and the
  // rest come out underconfident.
  kLog,
};
[[nodiscard]] const char* ToString(CalibrationLoss loss);

// Fits the piecewise form (up to `knots` knots at quantiles 0 .. 0.95 of the samples' knot
// coordinates, >= 1; a scale and a mix per knot; the returned key is `key`, which must be what the
// samples' distinct_postures hold) by minimising `loss` averaged over `samples` (scores from
// leave-one-out folds, so that they are out-of-sample), with damped Newton steps (Gauss-Newton
// for the Brier score) from a few fixed starts. fitted_nll is the fit's mean negative
// log-likelihood whichever the loss. Deterministic. Throws std::invalid_argument for no
// samples, mismatched score sizes, a label outside [0, C) or a sample Calibration would reject.
[[nodiscard]] Calibration FitCalibration(const std::vector<CalibrationSample>& samples,
                                         int knots = 7,
                                         CalibrationKey key = CalibrationKey::kDistinctPostures,
                                         CalibrationLoss loss = CalibrationLoss::kBrier);

// Mean negative log-likelihood (nats) of the true class under `calibration`; throws like
// FitCalibration.
[[nodiscard]] double CalibrationNll(const Calibration& calibration,
                                    const std::vector<CalibrationSample>& samples);

}  // namespace foresight::prediction
