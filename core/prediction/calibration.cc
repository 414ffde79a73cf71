#include "core/prediction/calibration.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace foresight::prediction {
namespace {

void CheckScores(const Eigen::Ref<const Eigen::VectorXd>& scores, int distinct_postures) {
  if (scores.size() == 0) throw std::invalid_argument("calibration: empty score vector");
  if (distinct_postures < 1) {
    throw std::invalid_argument("calibration: distinct_postures must be >= 1, got " +
                                std::to_string(distinct_postures));
  }
  bool any_finite = false;
  for (Eigen::Index c = 0; c < scores.size(); ++c) {
    const double s = scores(c);
    if (std::isnan(s) || s == std::numeric_limits<double>::infinity()) {
      throw std::invalid_argument("calibration: score of class " + std::to_string(c) + " is " +
                                  std::to_string(s));
    }
    any_finite = any_finite || std::isfinite(s);
  }
  if (!any_finite) throw std::invalid_argument("calibration: every class score is -inf");
}

// Multiplier applied to the raw scores.
double Scale(double log_scale, double exponent, int n) {
  return std::exp(log_scale - exponent * std::log(static_cast<double>(n)));
}

// -log p_label under the given parameters, for one sample.
double SampleNll(double log_scale, double exponent, double mix, const CalibrationSample& s) {
  const double a = Scale(log_scale, exponent, s.distinct_postures);
  const double max = s.scores.maxCoeff();
  double sum = 0.0;
  for (Eigen::Index c = 0; c < s.scores.size(); ++c) {
    if (std::isfinite(s.scores(c))) sum += std::exp(a * (s.scores(c) - max));
  }
  const double own = s.scores(s.label);
  const double classes = static_cast<double>(s.scores.size());
  const double p = std::isfinite(own) ? std::exp(a * (own - max)) / sum : 0.0;
  return -std::log(std::max((1.0 - mix) * p + mix / classes, 1e-300));
}

double MeanNll(double log_scale, double exponent, double mix,
               const std::vector<CalibrationSample>& samples) {
  double total = 0.0;
  for (const CalibrationSample& s : samples) total += SampleNll(log_scale, exponent, mix, s);
  return total / static_cast<double>(samples.size());
}

void CheckSamples(const std::vector<CalibrationSample>& samples) {
  if (samples.empty()) throw std::invalid_argument("FitCalibration: no samples");
  const Eigen::Index classes = samples.front().scores.size();
  for (size_t i = 0; i < samples.size(); ++i) {
    const CalibrationSample& s = samples[i];
    if (s.scores.size() != classes) {
      throw std::invalid_argument("FitCalibration: sample " + std::to_string(i) + " has " +
                                  std::to_string(s.scores.size()) + " scores, expected " +
                                  std::to_string(classes));
    }
    if (s.label < 0 || s.label >= classes) {
      throw std::invalid_argument("FitCalibration: sample " + std::to_string(i) + " has label " +
                                  std::to_string(s.label) + " outside [0, " +
                                  std::to_string(classes) + ")");
    }
    CheckScores(s.scores, s.distinct_postures);
  }
}

}  // namespace

Eigen::VectorXd CalibratedPosterior(const Calibration& calibration,
                                    const Eigen::Ref<const Eigen::VectorXd>& scores,
                                    int distinct_postures) {
  CheckScores(scores, distinct_postures);
  const double a = calibration.calibrated
                       ? Scale(calibration.log_scale, calibration.count_exponent, distinct_postures)
                       : 1.0;
  const double max = scores.maxCoeff();
  Eigen::VectorXd p(scores.size());
  for (Eigen::Index c = 0; c < scores.size(); ++c) {
    p(c) = std::isfinite(scores(c)) ? std::exp(a * (scores(c) - max)) : 0.0;
  }
  p /= p.sum();
  if (calibration.calibrated && calibration.uniform_mix > 0.0) {
    p = (1.0 - calibration.uniform_mix) * p.array() +
        calibration.uniform_mix / static_cast<double>(p.size());
  }
  return p;
}

double CalibrationNll(const Calibration& calibration, const std::vector<CalibrationSample>& samples) {
  CheckSamples(samples);
  if (!calibration.calibrated) return MeanNll(0.0, 0.0, 0.0, samples);
  return MeanNll(calibration.log_scale, calibration.count_exponent, calibration.uniform_mix,
                 samples);
}

namespace {

Calibration FitForMix(const std::vector<CalibrationSample>& samples, double mix) {
  // The exponent is kept in [-2, 2]: 0 = a constant temperature, 1 = a per-posture mean,
  // < 0 = evidence sharpening faster than the summed log-likelihood.
  auto objective = [&](const std::array<double, 2>& x) {
    const double e = std::clamp(x[1], -2.0, 2.0);
    return MeanNll(x[0], e, mix, samples) + 1e3 * (std::abs(x[1] - e));
  };
  // Nelder-Mead on (log_scale, exponent) from (log 0.1, 1): softmax(mean / 10) is a sensible
  // starting point for per-posture log-likelihoods.
  std::array<std::array<double, 2>, 3> simplex = {{{std::log(0.1), 1.0},
                                                   {std::log(0.1) + 1.0, 1.0},
                                                   {std::log(0.1), 0.7}}};
  std::array<double, 3> value{};
  for (int i = 0; i < 3; ++i) value[i] = objective(simplex[i]);
  for (int iter = 0; iter < 400; ++iter) {
    std::array<int, 3> order = {0, 1, 2};
    std::sort(order.begin(), order.end(), [&](int a, int b) { return value[a] < value[b]; });
    const int best = order[0], mid = order[1], worst = order[2];
    if (std::abs(value[worst] - value[best]) < 1e-10) break;
    std::array<double, 2> centroid{};
    for (int d = 0; d < 2; ++d) centroid[d] = 0.5 * (simplex[best][d] + simplex[mid][d]);
    auto along = [&](double t) {
      std::array<double, 2> p{};
      for (int d = 0; d < 2; ++d) p[d] = centroid[d] + t * (simplex[worst][d] - centroid[d]);
      return p;
    };
    const std::array<double, 2> reflected = along(-1.0);
    const double fr = objective(reflected);
    if (fr < value[best]) {
      const std::array<double, 2> expanded = along(-2.0);
      const double fe = objective(expanded);
      if (fe < fr) {
        simplex[worst] = expanded, value[worst] = fe;
      } else {
        simplex[worst] = reflected, value[worst] = fr;
      }
    } else if (fr < value[mid]) {
      simplex[worst] = reflected, value[worst] = fr;
    } else {
      const std::array<double, 2> contracted = along(0.5);
      const double fc = objective(contracted);
      if (fc < value[worst]) {
        simplex[worst] = contracted, value[worst] = fc;
      } else {
        for (int i : {mid, worst}) {
          for (int d = 0; d < 2; ++d) simplex[i][d] = 0.5 * (simplex[i][d] + simplex[best][d]);
          value[i] = objective(simplex[i]);
        }
      }
    }
  }
  int best = 0;
  for (int i = 1; i < 3; ++i) {
    if (value[i] < value[best]) best = i;
  }
  Calibration out;
  out.calibrated = true;
  out.log_scale = simplex[best][0];
  out.count_exponent = std::clamp(simplex[best][1], -2.0, 2.0);
  out.uniform_mix = mix;
  out.fitted_nll = MeanNll(out.log_scale, out.count_exponent, mix, samples);
  out.fitted_samples = static_cast<int>(samples.size());
  return out;
}

}  // namespace

Calibration FitCalibration(const std::vector<CalibrationSample>& samples) {
  CheckSamples(samples);
  Calibration best;
  for (const double mix : {0.0, 0.01, 0.02, 0.05, 0.1, 0.2}) {
    const Calibration c = FitForMix(samples, mix);
    if (!best.calibrated || c.fitted_nll < best.fitted_nll) best = c;
  }
  return best;
}

}  // namespace foresight::prediction
