#include "core/prediction/calibration.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace foresight::prediction {
namespace {

void CheckCount(double n) {
  if (!(n >= 1.0)) {
    throw std::invalid_argument("calibration: the knot coordinate must be >= 1, got " +
                                std::to_string(n));
  }
}

void CheckScores(const Eigen::Ref<const Eigen::VectorXd>& scores, double n) {
  if (scores.size() == 0) throw std::invalid_argument("calibration: empty score vector");
  CheckCount(n);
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

void CheckKnots(const Calibration& c) {
  if (c.knot_postures.size() != c.knot_scales.size()) {
    throw std::invalid_argument("calibration: " + std::to_string(c.knot_postures.size()) +
                                " knot positions but " + std::to_string(c.knot_scales.size()) +
                                " knot scales");
  }
  if (!c.knot_mixes.empty() && c.knot_mixes.size() != c.knot_postures.size()) {
    throw std::invalid_argument("calibration: " + std::to_string(c.knot_postures.size()) +
                                " knot positions but " + std::to_string(c.knot_mixes.size()) +
                                " knot mixes");
  }
  for (const double e : c.knot_mixes) {
    if (!(e >= 0.0 && e < 1.0)) {
      throw std::invalid_argument("calibration: knot mix " + std::to_string(e) +
                                  " is outside [0, 1)");
    }
  }
  for (size_t j = 0; j < c.knot_postures.size(); ++j) {
    const double n = c.knot_postures[j], a = c.knot_scales[j];
    if (!(n >= 1.0) || !std::isfinite(n) || (j > 0 && !(n > c.knot_postures[j - 1]))) {
      throw std::invalid_argument("calibration: knot " + std::to_string(j) + " at " +
                                  std::to_string(n) + " postures is not increasing and >= 1");
    }
    if (!(a >= 0.0) || !std::isfinite(a)) {
      throw std::invalid_argument("calibration: knot " + std::to_string(j) + " scale " +
                                  std::to_string(a) + " is not finite and >= 0");
    }
  }
}

// Interpolation of the piecewise form at n: a(n) = (1 - w) knot_scales[j] + w knot_scales[j + 1].
struct KnotWeight {
  int j = 0;
  double w = 0.0;
};

KnotWeight Locate(const std::vector<double>& knots, double n) {
  const int last = static_cast<int>(knots.size()) - 1;
  if (last <= 0 || n <= knots.front()) return {0, 0.0};
  if (n >= knots.back()) return {last - 1, 1.0};
  const auto above = std::upper_bound(knots.begin(), knots.end(), n);
  const int j = static_cast<int>(above - knots.begin()) - 1;
  const double lo = std::log(knots[j]), hi = std::log(knots[j + 1]);
  return {j, (std::log(n) - lo) / (hi - lo)};
}

double KnotScale(const std::vector<double>& knots, const std::vector<double>& scales, double n) {
  const KnotWeight k = Locate(knots, n);
  if (knots.size() == 1) return scales.front();
  return (1.0 - k.w) * scales[k.j] + k.w * scales[k.j + 1];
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

// One sample's loss at score multiplier a and uniform mix e, with its gradient and Hessian in
// (a, e).
struct SampleTerm {
  double f = 0.0;
  double fa = 0.0, fe = 0.0;
  double faa = 0.0, fae = 0.0, fee = 0.0;
};

// Normaliser, mean and variance of the centred scores under softmax(a * centred): what the
// derivatives of a softmax probability in a are made of.
struct SoftmaxMoments {
  double z = 0.0, mean = 0.0, var = 0.0;
};

// centred: scores minus their maximum (-inf allowed, skipped).
SoftmaxMoments Moments(const Eigen::VectorXd& centred, double a) {
  double z = 0.0, m1 = 0.0, m2 = 0.0;
  for (Eigen::Index c = 0; c < centred.size(); ++c) {
    const double s = centred(c);
    if (!std::isfinite(s)) continue;
    const double x = std::exp(a * s);
    z += x;
    m1 += x * s;
    m2 += x * s * s;
  }
  const double mean = m1 / z;
  return {z, mean, std::max(0.0, m2 / z - mean * mean)};
}

// -log p_label of one sample. centred: scores minus their maximum (-inf allowed), label: the
// true class.
SampleTerm LogTerm(const Eigen::VectorXd& centred, int label, double a, double e) {
  const auto [z, mean, var] = Moments(centred, a);
  const double own = centred(label);
  const double uniform = 1.0 / static_cast<double>(centred.size());
  const double p = std::isfinite(own) ? std::exp(a * own) / z : 0.0;
  const double dp = std::isfinite(own) ? p * (own - mean) : 0.0;
  const double d2p = std::isfinite(own) ? p * ((own - mean) * (own - mean) - var) : 0.0;
  const double q = std::max((1.0 - e) * p + e * uniform, 1e-300);
  const double qa = (1.0 - e) * dp, qe = uniform - p;
  SampleTerm t;
  t.f = -std::log(q);
  t.fa = -qa / q;
  t.fe = -qe / q;
  t.faa = -(1.0 - e) * d2p / q + t.fa * t.fa;
  t.fae = dp / q + t.fa * t.fe;
  t.fee = t.fe * t.fe;
  return t;
}

// The Brier score sum_c (q_c - [c = label])^2 of one sample, q = (1 - e) softmax(a s) + e / C,
// with its gradient and Gauss-Newton Hessian in (a, e): the residuals' own curvature is left
// out, which keeps the Hessian positive semi-definite for the damped Newton step.
SampleTerm BrierTerm(const Eigen::VectorXd& centred, int label, double a, double e) {
  const SoftmaxMoments m = Moments(centred, a);
  const double z = m.z, mean = m.mean;
  const double uniform = 1.0 / static_cast<double>(centred.size());
  SampleTerm t;
  for (Eigen::Index c = 0; c < centred.size(); ++c) {
    const double s = centred(c);
    const double p = std::isfinite(s) ? std::exp(a * s) / z : 0.0;
    const double qa = std::isfinite(s) ? (1.0 - e) * p * (s - mean) : 0.0;
    const double qe = uniform - p;
    const double r = (1.0 - e) * p + e * uniform - (c == label ? 1.0 : 0.0);
    t.f += r * r;
    t.fa += 2.0 * r * qa;
    t.fe += 2.0 * r * qe;
    t.faa += 2.0 * qa * qa;
    t.fae += 2.0 * qa * qe;
    t.fee += 2.0 * qe * qe;
  }
  return t;
}

// A sample prepared for fitting: centred scores and its knot interpolation weight.
struct Prepared {
  Eigen::VectorXd centred;
  int label = 0;
  KnotWeight k;
};

// Parameters x = [a_0 .. a_{J-1}, e_0 .. e_{J-1}].
double Objective(const std::vector<Prepared>& data, CalibrationLoss loss, const Eigen::VectorXd& x,
                 Eigen::VectorXd* grad, Eigen::MatrixXd* hess) {
  const int j_count = static_cast<int>(x.size() / 2);
  if (grad) grad->setZero(x.size());
  if (hess) hess->setZero(x.size(), x.size());
  double total = 0.0;
  for (const Prepared& p : data) {
    const int j0 = p.k.j, j1 = std::min(p.k.j + 1, j_count - 1);
    const double w0 = j_count == 1 ? 1.0 : 1.0 - p.k.w;
    const double w1 = j_count == 1 ? 0.0 : p.k.w;
    const double a = w0 * x(j0) + w1 * x(j1);
    const double e = w0 * x(j_count + j0) + w1 * x(j_count + j1);
    const SampleTerm t = loss == CalibrationLoss::kBrier ? BrierTerm(p.centred, p.label, a, e)
                                                         : LogTerm(p.centred, p.label, a, e);
    total += t.f;
    const int idx[4] = {j0, j1, j_count + j0, j_count + j1};
    const double w[4] = {w0, w1, w0, w1};
    const double g[4] = {t.fa, t.fa, t.fe, t.fe};
    if (grad) {
      for (int i = 0; i < 4; ++i) (*grad)(idx[i]) += w[i] * g[i];
    }
    if (hess) {
      // (a, a), (a, e), (e, e) blocks of the chain rule through the interpolation weights.
      const double h[2][2] = {{t.faa, t.fae}, {t.fae, t.fee}};
      for (int i = 0; i < 4; ++i) {
        for (int k = 0; k < 4; ++k) (*hess)(idx[i], idx[k]) += w[i] * w[k] * h[i / 2][k / 2];
      }
    }
  }
  const double n = static_cast<double>(data.size());
  if (grad) *grad /= n;
  if (hess) *hess /= n;
  return total / n;
}

// Smallest knot scale a fit returns: keeps the order of the raw scores in the posterior (a zero
// scale would tie every class, and ties count as errors) while leaving it uniform in practice.
constexpr double kMinScale = 1e-9;
// Largest knot mix a fit returns.
constexpr double kMaxMix = 0.9;

// Levenberg-Marquardt-damped Newton on the knot scales and mixes (projected onto their ranges).
// Stops when a lightly damped step gains less than 1e-10 (of the loss), or the damping exceeds
// 1e12.
Eigen::VectorXd FitKnots(const std::vector<Prepared>& data, CalibrationLoss loss, Eigen::VectorXd x,
                         double* value) {
  const int j_count = static_cast<int>(x.size() / 2);
  Eigen::VectorXd g;
  Eigen::MatrixXd h;
  double f = Objective(data, loss, x, &g, &h);
  double lambda = 1e-4;
  for (int iter = 0; iter < 300 && lambda < 1e12; ++iter) {
    Eigen::MatrixXd damped = h;
    for (Eigen::Index i = 0; i < x.size(); ++i) damped(i, i) += lambda * std::abs(h(i, i)) + 1e-12;
    // A parameter held at its bound by a gradient pushing past it stays there: the step is
    // taken in the others only (projecting a full step instead distorts it, and the damping
    // then grows until the steps are too small to finish).
    Eigen::VectorXd free_g = g;
    for (int i = 0; i < 2 * j_count; ++i) {
      const bool scale = i < j_count;
      const double lo = scale ? kMinScale : 0.0;
      const double hi = scale ? std::numeric_limits<double>::infinity() : kMaxMix;
      if ((x(i) <= lo && g(i) > 0.0) || (x(i) >= hi && g(i) < 0.0)) {
        damped.row(i).setZero();
        damped.col(i).setZero();
        damped(i, i) = 1.0;
        free_g(i) = 0.0;
      }
    }
    const Eigen::VectorXd step = -damped.ldlt().solve(free_g);
    Eigen::VectorXd trial = x + step;
    for (int j = 0; j < j_count; ++j) {
      trial(j) = std::max(kMinScale, trial(j));
      trial(j_count + j) = std::clamp(trial(j_count + j), 0.0, kMaxMix);
    }
    const double ft = trial.allFinite() ? Objective(data, loss, trial, nullptr, nullptr)
                                        : std::numeric_limits<double>::infinity();
    if (ft < f) {
      const double gain = f - ft;
      x = trial;
      f = Objective(data, loss, x, &g, &h);
      if (gain < 1e-10 && lambda <= 1e-3) break;
      lambda = std::max(1e-6, lambda / 4.0);
    } else {
      lambda *= 8.0;
    }
  }
  *value = f;
  return x;
}

}  // namespace

double CalibrationScale(const Calibration& calibration, double n) {
  CheckCount(n);
  if (!calibration.calibrated) return 1.0;
  if (!calibration.knot_postures.empty() || !calibration.knot_scales.empty()) {
    CheckKnots(calibration);
    return KnotScale(calibration.knot_postures, calibration.knot_scales, n);
  }
  return std::exp(calibration.log_scale - calibration.count_exponent * std::log(n));
}

double CalibrationMix(const Calibration& calibration, double n) {
  CheckCount(n);
  if (!calibration.calibrated) return 0.0;
  if (!calibration.knot_mixes.empty()) {
    CheckKnots(calibration);
    return KnotScale(calibration.knot_postures, calibration.knot_mixes, n);
  }
  return calibration.uniform_mix;
}

Eigen::VectorXd CalibratedPosterior(const Calibration& calibration,
                                    const Eigen::Ref<const Eigen::VectorXd>& scores, double n) {
  CheckScores(scores, n);
  const double a = CalibrationScale(calibration, n);
  const double max = scores.maxCoeff();
  Eigen::VectorXd p(scores.size());
  for (Eigen::Index c = 0; c < scores.size(); ++c) {
    p(c) = std::isfinite(scores(c)) ? std::exp(a * (scores(c) - max)) : 0.0;
  }
  p /= p.sum();
  const double mix = CalibrationMix(calibration, n);
  if (mix > 0.0) p = (1.0 - mix) * p.array() + mix / static_cast<double>(p.size());
  return p;
}

double CalibrationNll(const Calibration& calibration,
                      const std::vector<CalibrationSample>& samples) {
  CheckSamples(samples);
  double total = 0.0;
  for (const CalibrationSample& s : samples) {
    const Eigen::VectorXd p = CalibratedPosterior(calibration, s.scores, s.distinct_postures);
    total += -std::log(std::max(p(s.label), 1e-300));
  }
  return total / static_cast<double>(samples.size());
}

const char* ToString(CalibrationLoss loss) {
  switch (loss) {
    case CalibrationLoss::kBrier:
      return "brier";
    case CalibrationLoss::kLog:
      return "log";
  }
  return "unknown";
}

Calibration FitCalibration(const std::vector<CalibrationSample>& samples, int knots,
                           CalibrationKey key, CalibrationLoss loss) {
  CheckSamples(samples);
  if (knots < 1) {
    throw std::invalid_argument("FitCalibration: knots must be >= 1, got " + std::to_string(knots));
  }
  // Knots at quantiles 0 .. kTopQuantile of the knot coordinates (duplicates merged): the top
  // few percent (a progress coordinate is unbounded; a motion that wanders far) get the last
  // knot's constant instead of a knot fitted on a handful of outliers.
  constexpr double kTopQuantile = 0.95;
  std::vector<double> counts;
  counts.reserve(samples.size());
  for (const CalibrationSample& s : samples) counts.push_back(s.distinct_postures);
  std::sort(counts.begin(), counts.end());
  std::vector<double> knot_at;
  for (int j = 0; j < knots; ++j) {
    const double q = knots == 1 ? 0.5 : kTopQuantile * j / (knots - 1.0);
    const double n = counts[static_cast<size_t>(std::lround(q * (counts.size() - 1)))];
    if (knot_at.empty() || n > knot_at.back()) knot_at.push_back(n);
  }
  std::vector<Prepared> data;
  data.reserve(samples.size());
  for (const CalibrationSample& s : samples) {
    Prepared p;
    p.centred = s.scores.array() - s.scores.maxCoeff();
    p.label = s.label;
    p.k = Locate(knot_at, s.distinct_postures);
    data.push_back(std::move(p));
  }
  // Starts: softmax of the per-posture mean log-likelihood over 10 (see prediction.md 4.3), and
  // a scale of 1 / (the median gap between the top two scores of the samples nearest each knot),
  // which puts a typical sample mid-way between uniform and certain whatever the scores' scale
  // (where the first start saturates the softmax the gradient vanishes); each with a few uniform
  // mixes.
  const int j_count = static_cast<int>(knot_at.size());
  std::vector<std::vector<double>> gaps(static_cast<size_t>(j_count));
  for (const Prepared& p : data) {
    double second = -std::numeric_limits<double>::infinity();
    bool top_seen = false;
    for (Eigen::Index c = 0; c < p.centred.size(); ++c) {
      if (p.centred(c) == 0.0 && !top_seen) {
        top_seen = true;
      } else {
        second = std::max(second, p.centred(c));
      }
    }
    if (!std::isfinite(second)) continue;
    const int nearest = p.k.w > 0.5 ? std::min(p.k.j + 1, j_count - 1) : p.k.j;
    gaps[static_cast<size_t>(nearest)].push_back(-second);
  }
  std::vector<double> gap_scale(static_cast<size_t>(j_count), 0.0);
  for (int j = 0; j < j_count; ++j) {
    std::vector<double>& g = gaps[static_cast<size_t>(j)];
    if (g.empty()) continue;
    std::nth_element(g.begin(), g.begin() + static_cast<std::ptrdiff_t>(g.size() / 2), g.end());
    const double median = g[g.size() / 2];
    if (median > 0.0 && std::isfinite(median)) gap_scale[static_cast<size_t>(j)] = 1.0 / median;
  }
  Calibration best;
  best.key = key;
  Eigen::VectorXd best_x;
  double best_value = std::numeric_limits<double>::infinity();
  for (int start = 0; start < 6; ++start) {
    const double mix = start % 3 == 0 ? 0.02 : start % 3 == 1 ? 0.1 : 0.3;
    Eigen::VectorXd x(2 * j_count);
    for (int j = 0; j < j_count; ++j) {
      const double by_gap = gap_scale[static_cast<size_t>(j)];
      x(j) = start < 3 || !(by_gap > 0.0) ? 0.1 / knot_at[j] : by_gap;
      x(j_count + j) = mix;
    }
    double value = 0.0;
    x = FitKnots(data, loss, x, &value);
    if (!best.calibrated || value < best_value) {
      best.calibrated = true;
      best.knot_postures = knot_at;
      best.knot_scales.assign(x.data(), x.data() + j_count);
      best.knot_mixes.assign(x.data() + j_count, x.data() + x.size());
      best.uniform_mix = x.tail(j_count).mean();
      best_x = x;
      best_value = value;
    }
  }
  best.fitted_nll = loss == CalibrationLoss::kLog
                        ? best_value
                        : Objective(data, CalibrationLoss::kLog, best_x, nullptr, nullptr);
  best.fitted_samples = static_cast<int>(samples.size());
  return best;
}

}  // namespace foresight::prediction
