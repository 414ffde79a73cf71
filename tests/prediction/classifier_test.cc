// Online phase-chain classifier and posterior calibration.
#include "core/prediction/classifier.h"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>
#include <vector>

#include "core/motion/trajectory.h"
#include "core/prediction/calibration.h"

namespace foresight::prediction {
namespace {

constexpr int kDof = 3;
constexpr int kStates = 10;

// Class c moves along DoF c from 0 to 1 over its phase; small isotropic covariance.
PhaseChain LineChain(int axis) {
  Eigen::MatrixXd means = Eigen::MatrixXd::Zero(kDof, kStates);
  for (int j = 0; j < kStates; ++j) means(axis, j) = j / (kStates - 1.0);
  std::vector<Eigen::MatrixXd> covs(kStates, 0.01 * Eigen::MatrixXd::Identity(kDof, kDof));
  PhaseChainParams p;
  p.states = kStates;
  p.nominal_postures = 40;
  return PhaseChain(means, covs, p);
}

std::shared_ptr<const ClassifierModel> TwoLines() {
  auto m = std::make_shared<ClassifierModel>();
  m->chains = {LineChain(0), LineChain(1)};
  return m;
}

Eigen::VectorXd Posture(int axis, double s) {
  Eigen::VectorXd q = Eigen::VectorXd::Zero(kDof);
  q(axis) = s;
  return q;
}

// Streams a motion along `axis` of `n` postures; returns the classifier.
MotionClassifier Play(int axis, int n) {
  MotionClassifier c(TwoLines());
  for (int i = 0; i < n; ++i) c.Update(0.02 * i, Posture(axis, i / (n - 1.0)));
  return c;
}

TEST(ClassifierTest, RecognisesTheMotionAtSeveralSpeeds) {
  for (const int n : {20, 40, 80}) {  // 0.5x, 1x, 2x the nominal 40 postures
    for (int axis = 0; axis < 2; ++axis) {
      const MotionClassifier c = Play(axis, n);
      const Eigen::VectorXd p = c.Posterior();
      EXPECT_GT(p(axis), 0.99) << "n = " << n << " axis " << axis;
      EXPECT_NEAR(p.sum(), 1.0, 1e-12);
      EXPECT_GT(c.PhaseEstimate()(axis), 0.8) << "the chain should be near its end";
    }
  }
}

TEST(ClassifierTest, IncrementalScoresEqualARescoringFromScratch) {
  MotionClassifier online(TwoLines());
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 0.05);
  std::vector<Eigen::VectorXd> seen;
  for (int i = 0; i < 30; ++i) {
    Eigen::VectorXd q = Posture(1, i / 29.0);
    for (int d = 0; d < kDof; ++d) q(d) += noise(rng);
    online.Update(0.02 * i, q);
    seen.push_back(q);
    MotionClassifier fresh(TwoLines());
    for (size_t k = 0; k < seen.size(); ++k) fresh.Update(0.02 * k, seen[k]);
    EXPECT_NEAR((online.scores() - fresh.scores()).cwiseAbs().maxCoeff(), 0.0, 1e-9);
  }
}

TEST(ClassifierTest, ExactRepeatsCarryNoInformation) {
  MotionClassifier a(TwoLines()), b(TwoLines());
  for (int i = 0; i < 20; ++i) {
    const Eigen::VectorXd q = Posture(0, i / 19.0);
    EXPECT_TRUE(a.Update(0.03 * i, q));
    b.Update(0.03 * i, q);
    EXPECT_FALSE(b.Update(0.03 * i + 0.01, q));  // the same frame saved twice
  }
  EXPECT_EQ(a.scores(), b.scores());
  EXPECT_EQ(b.postures(), 40);
  EXPECT_EQ(b.distinct_postures(), 20);
}

TEST(ClassifierTest, UniformBeforeAnyPosture) {
  const MotionClassifier c(TwoLines());
  EXPECT_DOUBLE_EQ(c.Posterior()(0), 0.5);
  EXPECT_DOUBLE_EQ(c.Posterior()(1), 0.5);
}

// A two-line model with a progress step: one nominal posture per 0.025 DoF units of reach.
std::shared_ptr<const ClassifierModel> TwoLinesWithProgress(bool keyed) {
  auto m = std::make_shared<ClassifierModel>(*TwoLines());
  m->progress_step = 0.025;
  if (keyed) {
    m->calibration.calibrated = true;
    m->calibration.key = CalibrationKey::kProgress;
    m->calibration.knot_postures = {2.0, 20.0};
    m->calibration.knot_scales = {0.01, 0.5};
    m->calibration.knot_mixes = {0.8, 0.0};
  }
  return m;
}

// Progress counts how far the person has moved, not how many postures were seen: the same
// motion played 2x or 4x slower (more postures) reaches the same progress, while the posture
// count grows; standing still with jitter does not add up.
TEST(ClassifierTest, ProgressDoesNotGrowWithASlowerMotion) {
  const auto model = TwoLinesWithProgress(true);
  std::vector<double> final_progress;
  for (const int n : {20, 40, 80}) {
    MotionClassifier c(model);
    EXPECT_DOUBLE_EQ(c.progress(), 1.0) << "before any posture";
    double last = 1.0;
    for (int i = 0; i < n; ++i) {
      c.Update(0.02 * i, Posture(0, 0.5 * i / (n - 1.0)));
      EXPECT_GE(c.progress(), last) << "non-decreasing";
      last = c.progress();
    }
    EXPECT_EQ(c.distinct_postures(), n);
    EXPECT_DOUBLE_EQ(c.calibration_coordinate(), c.progress());
    final_progress.push_back(c.progress());
    EXPECT_NEAR(c.Posterior().sum(), 1.0, 1e-12);
  }
  // 0.5 DoF units from the start = 20 steps of 0.025.
  for (const double p : final_progress) EXPECT_NEAR(p, 21.0, 1e-9);
  // Jitter of +-0.01 around a rest posture for 200 frames: the reach stays under 0.02.
  MotionClassifier rest(model);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> jitter(-0.01, 0.01);
  for (int i = 0; i < 200; ++i) {
    Eigen::VectorXd q = Posture(0, 0.0);
    q(0) += jitter(rng);
    rest.Update(0.02 * i, q);
  }
  EXPECT_LT(rest.progress(), 1.0 + 0.02 / 0.025 + 1e-9);
  EXPECT_GT(rest.distinct_postures(), 150);
  // Without a progress step, progress is the posture count.
  const MotionClassifier plain = Play(0, 12);
  EXPECT_DOUBLE_EQ(plain.progress(), 12.0);
  EXPECT_DOUBLE_EQ(plain.calibration_coordinate(), 12.0);
}

TEST(ClassifierTest, ProgressKeyNeedsAProgressStep) {
  auto m = std::make_shared<ClassifierModel>(*TwoLinesWithProgress(true));
  m->progress_step = 0.0;
  EXPECT_THROW(MotionClassifier{m}, std::invalid_argument);
  m->progress_step = -1.0;
  EXPECT_THROW(MotionClassifier{m}, std::invalid_argument);
  m->progress_step = std::numeric_limits<double>::infinity();
  EXPECT_THROW(MotionClassifier{m}, std::invalid_argument);
  m->calibration.key = CalibrationKey::kDistinctPostures;
  m->progress_step = 0.0;
  EXPECT_NO_THROW(MotionClassifier{m});
}

// Bad input throws std::invalid_argument with a message and leaves the state unchanged.
TEST(ClassifierTest, BadInputThrowsAndLeavesStateUnchanged) {
  MotionClassifier c = Play(0, 10);  // last timestamp 0.18 s
  const Eigen::VectorXd scores = c.scores();
  const int postures = c.postures();
  const Eigen::VectorXd posterior = c.Posterior();
  const double progress = c.progress();
  auto expect_rejected = [&](double t, const Eigen::VectorXd& q, const std::string& needle) {
    try {
      c.Update(t, q);
      ADD_FAILURE() << "expected std::invalid_argument for " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
    EXPECT_EQ(c.scores(), scores);
    EXPECT_EQ(c.postures(), postures);
    EXPECT_EQ(c.Posterior(), posterior);
    EXPECT_EQ(c.progress(), progress);
  };
  expect_rejected(1.0, Eigen::VectorXd::Zero(kDof + 1), "4 DoF");
  Eigen::VectorXd nan = Posture(0, 0.5);
  nan(1) = std::numeric_limits<double>::quiet_NaN();
  expect_rejected(1.0, nan, "DoF 1");
  Eigen::VectorXd inf = Posture(0, 0.5);
  inf(2) = std::numeric_limits<double>::infinity();
  expect_rejected(1.0, inf, "DoF 2");
  expect_rejected(0.1, Posture(0, 0.5), "backwards");
  expect_rejected(std::numeric_limits<double>::quiet_NaN(), Posture(0, 0.5), "not finite");
  // Still usable afterwards, and an equal timestamp is accepted.
  EXPECT_NO_THROW(c.Update(0.18, Posture(0, 1.0)));
}

TEST(CalibrationTest, TemperatureTamesAnOverconfidentScore) {
  // Scores that favour the true class by a noisy margin that grows with n: the plain softmax is
  // near 1 even when wrong; the fitted calibration must lower the NLL.
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<CalibrationSample> samples;
  for (int i = 0; i < 400; ++i) {
    const int n = 5 + i % 50;
    CalibrationSample s;
    s.label = i % 4;
    s.distinct_postures = n;
    s.scores = Eigen::VectorXd::Zero(4);
    for (int c = 0; c < 4; ++c) s.scores(c) = n * (0.5 * noise(rng) + (c == s.label ? 0.3 : 0.0));
    samples.push_back(s);
  }
  const Calibration none;
  const Calibration fit = FitCalibration(samples);
  EXPECT_TRUE(fit.calibrated);
  EXPECT_LT(CalibrationNll(fit, samples), 0.7 * CalibrationNll(none, samples));
  EXPECT_LT(fit.fitted_nll, std::log(4.0));  // better than uniform
  const Eigen::VectorXd p =
      CalibratedPosterior(fit, samples[0].scores, samples[0].distinct_postures);
  EXPECT_NEAR(p.sum(), 1.0, 1e-12);
}

TEST(CalibrationTest, PiecewiseScaleInterpolatesInLogPostures) {
  Calibration c;
  c.calibrated = true;
  c.knot_postures = {4.0, 16.0, 64.0};
  c.knot_scales = {0.5, 0.1, 0.02};
  EXPECT_DOUBLE_EQ(CalibrationScale(c, 4), 0.5);
  EXPECT_DOUBLE_EQ(CalibrationScale(c, 16), 0.1);
  EXPECT_NEAR(CalibrationScale(c, 8), 0.3, 1e-12) << "half way in log n";
  EXPECT_DOUBLE_EQ(CalibrationScale(c, 1), 0.5) << "constant before the first knot";
  EXPECT_DOUBLE_EQ(CalibrationScale(c, 500), 0.02) << "constant after the last knot";
  // A fractional coordinate (progress): sqrt(32) is a quarter of the way from 4 to 16 in log n.
  EXPECT_NEAR(CalibrationScale(c, std::sqrt(32.0)), 0.4, 1e-12);
  EXPECT_THROW((void)CalibrationScale(c, 0.5), std::invalid_argument);
  EXPECT_THROW((void)CalibrationScale(c, std::numeric_limits<double>::quiet_NaN()),
               std::invalid_argument);
  // The posterior uses the scale: two classes 10 nats apart at n = 16 give softmax(1, 0).
  const Eigen::VectorXd p = CalibratedPosterior(c, Eigen::Vector2d(10.0, 0.0), 16);
  EXPECT_NEAR(p(0), 1.0 / (1.0 + std::exp(-1.0)), 1e-12);
  // Per-knot mixes interpolate the same way and are mixed in.
  c.knot_mixes = {0.4, 0.2, 0.0};
  EXPECT_NEAR(CalibrationMix(c, 8), 0.3, 1e-12);
  EXPECT_DOUBLE_EQ(CalibrationMix(c, 100), 0.0);
  const Eigen::VectorXd pm = CalibratedPosterior(c, Eigen::Vector2d(10.0, 0.0), 16);
  EXPECT_NEAR(pm(0), 0.8 / (1.0 + std::exp(-1.0)) + 0.1, 1e-12);
  c.knot_mixes = {0.4, 1.2, 0.0};
  EXPECT_THROW((void)CalibrationMix(c, 8), std::invalid_argument);
  c.knot_mixes.clear();
  Calibration bad = c;
  bad.knot_postures = {4.0, 2.0, 64.0};
  EXPECT_THROW((void)CalibrationScale(bad, 5), std::invalid_argument);
  bad = c;
  bad.knot_scales = {0.5, -0.1, 0.02};
  EXPECT_THROW((void)CalibrationScale(bad, 5), std::invalid_argument);
  bad = c;
  bad.knot_scales.pop_back();
  EXPECT_THROW((void)CalibrationScale(bad, 5), std::invalid_argument);
}

// A class drawn from softmax(a * scores).
int DrawFromSoftmax(double a, const Eigen::VectorXd& scores, std::mt19937_64* rng) {
  Eigen::VectorXd p = (a * (scores.array() - scores.maxCoeff())).exp();
  p /= p.sum();
  double r = std::uniform_real_distribution<double>(0.0, 1.0)(*rng);
  for (Eigen::Index c = 0; c < p.size(); ++c) {
    if ((r -= p(c)) < 0.0) return static_cast<int>(c);
  }
  return static_cast<int>(p.size()) - 1;
}

TEST(CalibrationTest, RecoversATemperatureThatChangesWithTheEvidenceCount) {
  // Labels drawn from softmax(a(n) S) with a = 0.5 for short prefixes and 0.05 for long ones:
  // no single power law of n fits both; the knots must recover both levels.
  std::mt19937_64 rng(11);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<CalibrationSample> samples;
  for (int i = 0; i < 6000; ++i) {
    CalibrationSample s;
    s.distinct_postures = i % 2 == 0 ? 5 + i % 7 : 60 + i % 11;
    const double a = s.distinct_postures < 20 ? 0.5 : 0.05;
    const double spread = s.distinct_postures < 20 ? 4.0 : 40.0;
    s.scores.resize(4);
    for (int c = 0; c < 4; ++c) s.scores(c) = spread * noise(rng);
    s.label = DrawFromSoftmax(a, s.scores, &rng);
    samples.push_back(s);
  }
  const Calibration fit = FitCalibration(samples);
  ASSERT_GE(fit.knot_postures.size(), 2u);
  EXPECT_NEAR(CalibrationScale(fit, 8), 0.5, 0.12);
  EXPECT_NEAR(CalibrationScale(fit, 65), 0.05, 0.012);
  EXPECT_LT(CalibrationMix(fit, 8), 0.1) << "the labels follow the softmax: little uniform mass";
  EXPECT_LT(CalibrationMix(fit, 65), 0.1);
  // One knot (a constant temperature) is nested: more knots never fit worse.
  const Calibration flat = FitCalibration(samples, 1);
  EXPECT_LE(fit.fitted_nll, flat.fitted_nll + 1e-9);
  EXPECT_EQ(fit.fitted_samples, 6000);
  EXPECT_EQ(fit.key, CalibrationKey::kDistinctPostures);
  // The same on a continuous coordinate (progress: 1.37 x the count, non-integer knots).
  std::vector<CalibrationSample> stretched = samples;
  for (CalibrationSample& s : stretched) s.distinct_postures *= 1.37;
  const Calibration on_progress = FitCalibration(stretched, 7, CalibrationKey::kProgress);
  EXPECT_EQ(on_progress.key, CalibrationKey::kProgress);
  EXPECT_NEAR(CalibrationScale(on_progress, 8 * 1.37), 0.5, 0.12);
  EXPECT_NEAR(CalibrationScale(on_progress, 65 * 1.37), 0.05, 0.012);
}

TEST(CalibrationTest, FitDoesNotDependOnTheScaleOfTheScores) {
  // Labels from softmax(2e-5 S) with score gaps of 1e5 nats (long prefixes of tight densities):
  // the default start 0.1 / n saturates the softmax, where the gradient vanishes. The fit must
  // find the same optimum as on the scores divided by 1e5 (scale 2), up to that factor.
  std::mt19937_64 rng(23);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<CalibrationSample> big, small;
  for (int i = 0; i < 3000; ++i) {
    CalibrationSample s;
    s.distinct_postures = 20 + i % 30;
    s.scores.resize(5);
    for (int c = 0; c < 5; ++c) s.scores(c) = 1e5 * noise(rng);
    s.label = DrawFromSoftmax(2e-5, s.scores, &rng);
    big.push_back(s);
    s.scores /= 1e5;
    small.push_back(s);
  }
  const Calibration fit_big = FitCalibration(big, 3);
  const Calibration fit_small = FitCalibration(small, 3);
  EXPECT_NEAR(fit_big.fitted_nll, fit_small.fitted_nll, 1e-3);
  for (const double n : {20.0, 35.0, 49.0}) {
    EXPECT_NEAR(CalibrationScale(fit_big, n), 2e-5, 5e-6) << "n = " << n;
    EXPECT_NEAR(1e5 * CalibrationScale(fit_big, n), CalibrationScale(fit_small, n),
                0.05 * CalibrationScale(fit_small, n))
        << "n = " << n;
  }
}

// Mean multi-class Brier score of `c` on the samples.
double Brier(const Calibration& c, const std::vector<CalibrationSample>& samples) {
  double total = 0.0;
  for (const CalibrationSample& s : samples) {
    Eigen::VectorXd p = CalibratedPosterior(c, s.scores, s.distinct_postures);
    p(s.label) -= 1.0;
    total += p.squaredNorm();
  }
  return total / static_cast<double>(samples.size());
}

// Expected calibration error of the top class, 10 equal-width bins.
double Ece(const Calibration& c, const std::vector<CalibrationSample>& samples) {
  std::vector<double> conf(10, 0.0), hits(10, 0.0);
  for (const CalibrationSample& s : samples) {
    const Eigen::VectorXd p = CalibratedPosterior(c, s.scores, s.distinct_postures);
    Eigen::Index top = 0;
    const double q = p.maxCoeff(&top);
    const int b = std::clamp(static_cast<int>(std::ceil(q * 10)) - 1, 0, 9);
    conf[b] += q;
    hits[b] += top == s.label ? 1.0 : 0.0;
  }
  double e = 0.0;
  for (int b = 0; b < 10; ++b) e += std::abs(hits[b] - conf[b]);
  return e / static_cast<double>(samples.size());
}

// Samples whose labels follow softmax(0.3 S) except for a few prefixes that look confidently
// like another class than their own (a person starting one motion the way another class does).
std::vector<CalibrationSample> WithConfidentErrors(double error_share, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<CalibrationSample> samples;
  for (int i = 0; i < 4000; ++i) {
    CalibrationSample s;
    s.distinct_postures = 5 + i % 40;
    s.scores.resize(4);
    for (int c = 0; c < 4; ++c) s.scores(c) = 6.0 * noise(rng);
    s.label = DrawFromSoftmax(0.3, s.scores, &rng);
    if (unit(rng) < error_share) {
      Eigen::Index top = 0;
      s.scores.maxCoeff(&top);
      s.scores(top) += 12.0;  // well ahead of the rest
      s.label = static_cast<int>((top + 1) % 4);
    }
    samples.push_back(s);
  }
  return samples;
}

TEST(CalibrationTest, EachLossReachesItsOwnOptimum) {
  const std::vector<CalibrationSample> samples = WithConfidentErrors(0.05, 31);
  const Calibration brier =
      FitCalibration(samples, 3, CalibrationKey::kDistinctPostures, CalibrationLoss::kBrier);
  const Calibration log =
      FitCalibration(samples, 3, CalibrationKey::kDistinctPostures, CalibrationLoss::kLog);
  EXPECT_LE(Brier(brier, samples), Brier(log, samples) + 1e-9);
  EXPECT_LE(CalibrationNll(log, samples), CalibrationNll(brier, samples) + 1e-9);
  EXPECT_NEAR(brier.fitted_nll, CalibrationNll(brier, samples), 1e-9) << "the NLL, not the Brier";
  EXPECT_NEAR(log.fitted_nll, CalibrationNll(log, samples), 1e-9);
  // A minimum: no single knot's scale or mix moved a little (within its range) does better.
  const double best = Brier(brier, samples);
  for (size_t j = 0; j < brier.knot_postures.size(); ++j) {
    for (const double step : {-1e-3, 1e-3}) {
      Calibration moved = brier;
      moved.knot_scales[j] = std::max(1e-9, moved.knot_scales[j] * (1.0 + step));
      EXPECT_GE(Brier(moved, samples), best - 1e-9) << "knot " << j << " scale " << step;
      moved = brier;
      moved.knot_mixes[j] = std::clamp(moved.knot_mixes[j] + step, 0.0, 0.9);
      EXPECT_GE(Brier(moved, samples), best - 1e-9) << "knot " << j << " mix " << step;
    }
  }
}

TEST(CalibrationTest, BrierFitIsNotRuledByAFewConfidentErrors) {
  // 8% of the prefixes are confidently wrong. Their log loss grows without bound with the
  // sharpness of the softmax, so the log fit softens the temperature for every prefix and the
  // other 92% come out underconfident; the Brier score pays at most 2 per error, keeps the
  // temperature sharp and hedges with the uniform mix: a lower ECE and Brier score, on the
  // fitted samples and on new ones.
  const std::vector<CalibrationSample> fit_on = WithConfidentErrors(0.08, 41);
  const std::vector<CalibrationSample> test_on = WithConfidentErrors(0.08, 42);
  const Calibration brier =
      FitCalibration(fit_on, 3, CalibrationKey::kDistinctPostures, CalibrationLoss::kBrier);
  const Calibration log =
      FitCalibration(fit_on, 3, CalibrationKey::kDistinctPostures, CalibrationLoss::kLog);
  for (const double n : {5.0, 20.0, 44.0}) {
    EXPECT_GT(CalibrationScale(brier, n), CalibrationScale(log, n)) << "n = " << n;
  }
  EXPECT_LT(Ece(brier, fit_on), Ece(log, fit_on));
  EXPECT_LT(Ece(brier, test_on), Ece(log, test_on));
  EXPECT_LT(Brier(brier, test_on), Brier(log, test_on));
  EXPECT_STREQ(ToString(CalibrationLoss::kBrier), "brier");
  EXPECT_STREQ(ToString(CalibrationLoss::kLog), "log");
}

TEST(CalibrationTest, RejectsBadSamples) {
  EXPECT_THROW((void)FitCalibration({}), std::invalid_argument);
  CalibrationSample s{Eigen::VectorXd::Zero(3), 4, 3};
  EXPECT_THROW((void)FitCalibration({s}), std::invalid_argument);
  EXPECT_THROW((void)CalibratedPosterior(Calibration{}, Eigen::VectorXd::Zero(3), 0),
               std::invalid_argument);
}

// A joint [phase, q] GMM over `dof` DoF whose components lie along DoF `axis` (q_axis =
// phase / 99), the shape of a trained class model.
Gmm LineJointGmm(int axis, int dof = kDof) {
  constexpr int kComponents = 8;
  Eigen::VectorXd w = Eigen::VectorXd::Constant(kComponents, 1.0 / kComponents);
  Eigen::MatrixXd mu = Eigen::MatrixXd::Zero(1 + dof, kComponents);
  std::vector<Eigen::MatrixXd> cov;
  for (int m = 0; m < kComponents; ++m) {
    mu(0, m) = 99.0 * m / (kComponents - 1);
    mu(1 + axis, m) = mu(0, m) / 99.0;
    Eigen::MatrixXd s = 0.002 * Eigen::MatrixXd::Identity(1 + dof, 1 + dof);
    s(0, 0) = 60.0;
    s(0, 1 + axis) = s(1 + axis, 0) = 60.0 / 99.0 * 0.9;  // q follows the phase inside a component
    s(1 + axis, 1 + axis) = 60.0 / (99.0 * 99.0) + 0.002;
    cov.push_back(s);
  }
  return Gmm(w, mu, cov);
}

std::shared_ptr<const ClassifierModel> TwoMixtures(const SpeedMixtureParams& p = {}) {
  auto m = std::make_shared<ClassifierModel>();
  m->mixtures.emplace_back(LineJointGmm(0), 1.0, 99.0, p);
  m->mixtures.emplace_back(LineJointGmm(1), 1.0, 99.0, p);
  return m;
}

TEST(SpeedMixtureTest, LogDensityEqualsTheJointGmmAtTheHypothesisPhase) {
  SpeedMixtureParams p;
  p.covariance_floor = 0.0;
  const Gmm g = LineJointGmm(0);
  const SpeedMixture mix(g, 1.0, 99.0, p);
  Eigen::VectorXd live = Eigen::VectorXd::Zero(mix.hypotheses());
  Eigen::VectorXd out(mix.hypotheses());
  Eigen::VectorXd scratch(mix.ScratchSize());
  const Eigen::VectorXd q = Posture(0, 0.4) + Eigen::VectorXd::Constant(kDof, 0.01);
  const double elapsed = 1.1;  // s
  mix.LogDensities(elapsed, q, live, out, scratch);
  for (int k = 0; k < mix.hypotheses(); ++k) {
    Eigen::VectorXd x(1 + kDof);
    x << mix.Phase(k, elapsed), q;
    EXPECT_NEAR(out(k), g.LogDensity(x), 1e-9) << "hypothesis " << k;
  }
  EXPECT_NEAR(mix.Phase(0, 1.1), std::min(99.0, 0.7 * 30.0 * 1.1), 1e-9);
  EXPECT_NEAR(mix.Phase(mix.hypotheses() - 1, 100.0), 99.0, 1e-12) << "clamped to the last phase";
  EXPECT_NEAR(std::log(mix.log_prior().array().exp().sum()), 0.0, 1e-12);
}

TEST(SpeedMixtureTest, RecognisesWarpedMotionsWithoutKnowingTheirLength) {
  // Nominal motion: 100 postures at 30 Hz. Played at 0.75x, 1x and 1.33x the duration.
  for (const int n : {75, 100, 133}) {
    for (int axis = 0; axis < 2; ++axis) {
      MotionClassifier c(TwoMixtures());
      for (int i = 0; i < n; ++i) c.Update(i / 30.0, Posture(axis, i / (n - 1.0)));
      EXPECT_GT(c.Posterior()(axis), 0.99) << "n = " << n << " axis " << axis;
      EXPECT_NEAR(c.PhaseEstimate()(axis), 1.0, 0.1) << "n = " << n;
    }
  }
  // Half way through a 1.33x motion the phase estimate is near 0.5, not at the 1x phase 0.67.
  MotionClassifier half(TwoMixtures());
  for (int i = 0; i < 67; ++i) half.Update(i / 30.0, Posture(1, i / 132.0));
  EXPECT_NEAR(half.PhaseEstimate()(1), 0.5, 0.12);
}

TEST(SpeedMixtureTest, ScoreIsTheLogAverageOverHypothesesAndRepeatsAreIgnored) {
  SpeedMixtureParams p;
  p.prune_nats = 1e9;  // no pruning: the score must equal the exact Bayesian model average
  const auto model = TwoMixtures(p);
  MotionClassifier c(model);
  std::vector<Eigen::VectorXd> seen;
  std::vector<double> times;
  for (int i = 0; i < 40; ++i) {
    const Eigen::VectorXd q = Posture(0, std::min(1.0, i / 80.0));
    EXPECT_TRUE(c.Update(i / 30.0, q));
    seen.push_back(q);
    times.push_back(i / 30.0);
    if (i % 10 == 3) {
      EXPECT_FALSE(c.Update(i / 30.0 + 0.01, q)) << "an exact repeat";
    }
  }
  const SpeedMixture& mix = model->mixtures[0];
  Eigen::VectorXd total = mix.log_prior();
  Eigen::VectorXd live = Eigen::VectorXd::Zero(mix.hypotheses());
  Eigen::VectorXd d(mix.hypotheses()), scratch(mix.ScratchSize());
  for (size_t i = 0; i < seen.size(); ++i) {
    mix.LogDensities(times[i], seen[i], live, d, scratch);
    total += d;
  }
  const double m = total.maxCoeff();
  EXPECT_NEAR(c.scores()(0), m + std::log((total.array() - m).exp().sum()), 1e-8);
  EXPECT_EQ(c.distinct_postures(), 40);
}

TEST(SpeedMixtureTest, VectorisedDensityMatchesTheGmmForAnyComponentCountAndKernel) {
  // Random full covariances and 1..13 components: padding lanes of the component layout, and
  // the AVX2 kernel's eight-lane passes with and without a four-lane tail. Both kernels (the
  // AVX2 one where the CPU has it) must give the GMM's density.
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int k_count = 1; k_count <= 13; ++k_count) {
    Eigen::VectorXd w = Eigen::VectorXd::Constant(k_count, 1.0 / k_count);
    Eigen::MatrixXd mu(1 + kDof, k_count);
    std::vector<Eigen::MatrixXd> cov;
    for (int m = 0; m < k_count; ++m) {
      mu(0, m) = 99.0 * m / std::max(1, k_count - 1);
      for (int d = 1; d <= kDof; ++d) mu(d, m) = 0.2 * n01(rng);
      Eigen::MatrixXd a(1 + kDof, 1 + kDof);
      for (int i = 0; i < a.size(); ++i) a(i) = 0.1 * n01(rng);
      Eigen::MatrixXd s = a * a.transpose() + 0.01 * Eigen::MatrixXd::Identity(1 + kDof, 1 + kDof);
      s(0, 0) += 30.0;
      cov.push_back(s);
    }
    const Gmm g(w, mu, cov);
    Eigen::VectorXd q(kDof);
    for (int d = 0; d < kDof; ++d) q(d) = 0.2 * n01(rng);
    for (const bool dispatch : {false, true}) {
      SpeedMixtureParams p;
      p.covariance_floor = 0.0;
      p.cpu_dispatch = dispatch;
      const SpeedMixture mix(g, 1.0, 99.0, p);
      if (!dispatch) {
        EXPECT_FALSE(mix.uses_avx2());
      }
      Eigen::VectorXd live = Eigen::VectorXd::Zero(mix.hypotheses());
      Eigen::VectorXd out(mix.hypotheses()), scratch(mix.ScratchSize());
      mix.LogDensities(1.3, q, live, out, scratch);
      for (int k = 0; k < mix.hypotheses(); ++k) {
        Eigen::VectorXd x(1 + kDof);
        x << mix.Phase(k, 1.3), q;
        EXPECT_NEAR(out(k), g.LogDensity(x), 1e-9)
            << k_count << " components, hypothesis " << k << ", avx2 " << mix.uses_avx2();
      }
    }
  }
}

TEST(ClassifierTest, RelativeDofsIgnoreWhereTheMotionStarts) {
  // DoF 2 relative to the first posture: a motion shifted by a constant along it scores exactly
  // like the unshifted one; with absolute DoF the shift changes the scores.
  auto relative = std::make_shared<ClassifierModel>(*TwoMixtures());
  relative->relative_dofs = {2};
  MotionClassifier plain(TwoMixtures()), shifted_abs(TwoMixtures());
  MotionClassifier base(relative), shifted(relative);
  for (int i = 0; i < 60; ++i) {
    const Eigen::VectorXd q = Posture(1, i / 99.0);
    Eigen::VectorXd moved = q;
    moved(2) += 0.7;
    base.Update(i / 30.0, q);
    shifted.Update(i / 30.0, moved);
    plain.Update(i / 30.0, q);
    shifted_abs.Update(i / 30.0, moved);
  }
  EXPECT_NEAR((base.scores() - shifted.scores()).cwiseAbs().maxCoeff(), 0.0, 1e-9);
  EXPECT_NEAR((base.scores() - plain.scores()).cwiseAbs().maxCoeff(), 0.0, 1e-9)
      << "the first posture has DoF 2 = 0, so relative = absolute here";
  EXPECT_GT((plain.scores() - shifted_abs.scores()).cwiseAbs().maxCoeff(), 1.0);
  EXPECT_GT(shifted.Posterior()(1), 0.99);
  // After Reset the next posture is the new reference.
  shifted.Reset();
  base.Reset();
  for (int i = 0; i < 10; ++i) {
    Eigen::VectorXd moved = Posture(0, i / 99.0);
    moved(2) -= 0.3;
    shifted.Update(i / 30.0, moved);
    base.Update(i / 30.0, Posture(0, i / 99.0));
  }
  EXPECT_NEAR((base.scores() - shifted.scores()).cwiseAbs().maxCoeff(), 0.0, 1e-9);
  // Invalid relative DoF are refused.
  for (const std::vector<int>& bad : {std::vector<int>{3}, std::vector<int>{-1},
                                      std::vector<int>{1, 0}, std::vector<int>{1, 1}}) {
    auto m = std::make_shared<ClassifierModel>(*TwoMixtures());
    m->relative_dofs = bad;
    EXPECT_THROW(MotionClassifier{m}, std::invalid_argument);
  }
}

TEST(SpeedMixtureTest, RejectsBadParamsAndMismatchedExperts) {
  SpeedMixtureParams p;
  p.min_speed = 2.0;
  p.max_speed = 1.0;
  EXPECT_THROW(SpeedMixture(LineJointGmm(0), 1.0, 99.0, p), std::invalid_argument);
  EXPECT_THROW(SpeedMixture(LineJointGmm(0), 0.0, 99.0, {}), std::invalid_argument);
  auto m = std::make_shared<ClassifierModel>();
  m->chains = {LineChain(0), LineChain(1)};
  m->mixtures.emplace_back(LineJointGmm(0), 1.0, 99.0, SpeedMixtureParams{});
  EXPECT_THROW(MotionClassifier{m}, std::invalid_argument);
}

// Joint [phase, q] GMM with one component at q-mean mu and q-block covariance s.
Gmm OneComponentJoint(const Eigen::Vector3d& mu, const Eigen::Matrix3d& s) {
  Eigen::MatrixXd mean = Eigen::MatrixXd::Zero(1 + kDof, 1);
  mean.block(1, 0, kDof, 1) = mu;
  Eigen::MatrixXd cov = Eigen::MatrixXd::Identity(1 + kDof, 1 + kDof);
  cov(0, 0) = 50.0;
  cov.block(1, 1, kDof, kDof) = s;
  return Gmm(Eigen::VectorXd::Ones(1), mean, {cov});
}

TEST(OutlierModelTest, PooledGaussianHasTheMixtureMomentsAndDensity) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01(0.0, 1.0);
  Eigen::Vector3d m1, m2;
  Eigen::Matrix3d a1, a2;
  for (int i = 0; i < 3; ++i) {
    m1(i) = n01(rng);
    m2(i) = n01(rng);
  }
  for (int i = 0; i < 9; ++i) {
    a1(i) = 0.3 * n01(rng);
    a2(i) = 0.3 * n01(rng);
  }
  const Eigen::Matrix3d s1 = a1 * a1.transpose() + 0.01 * Eigen::Matrix3d::Identity();
  const Eigen::Matrix3d s2 = a2 * a2.transpose() + 0.01 * Eigen::Matrix3d::Identity();
  const Gmm g1 = OneComponentJoint(m1, s1), g2 = OneComponentJoint(m2, s2);
  const OutlierModel pooled = OutlierModel::Pooled({&g1, &g2}, 0.01);
  EXPECT_EQ(pooled.dof(), kDof);
  EXPECT_DOUBLE_EQ(pooled.weight(), 0.01);
  // Law of total covariance of the equal-weight mixture of the two q-marginals.
  const Eigen::Vector3d mean = 0.5 * (m1 + m2);
  const Eigen::Matrix3d cov = 0.5 * (s1 + s2) + 0.25 * (m1 - m2) * (m1 - m2).transpose();
  const Gmm reference(Eigen::VectorXd::Ones(1), mean, {cov});
  for (int trial = 0; trial < 5; ++trial) {
    Eigen::VectorXd q(kDof);
    for (int i = 0; i < kDof; ++i) q(i) = 2.0 * n01(rng);
    EXPECT_NEAR(pooled.LogDensity(q), reference.LogDensity(q), 1e-9);
  }
  EXPECT_EQ(OutlierModel().weight(), 0.0);
  EXPECT_EQ(OutlierModel().dof(), 0);
  EXPECT_THROW((void)OutlierModel::Pooled({&g1}, 1.0), std::invalid_argument);
  EXPECT_THROW((void)OutlierModel::Pooled({&g1}, -0.1), std::invalid_argument);
  EXPECT_THROW((void)OutlierModel::Pooled({}, 0.1), std::invalid_argument);
  const Gmm g4 = LineJointGmm(0);  // dimension 4 as well: accepted
  EXPECT_NO_THROW((void)OutlierModel::Pooled({&g1, &g4}, 0.1));
  const Gmm g2d(Eigen::VectorXd::Ones(1), Eigen::MatrixXd::Zero(2, 1),
                {Eigen::MatrixXd::Identity(2, 2)});
  EXPECT_THROW((void)OutlierModel::Pooled({&g1, &g2d}, 0.1), std::invalid_argument);
  Eigen::Matrix3d singular = Eigen::Matrix3d::Zero();
  singular(0, 0) = 1.0;
  EXPECT_THROW(OutlierModel(mean, singular, 0.1), std::invalid_argument);
  EXPECT_THROW(OutlierModel(Eigen::VectorXd::Zero(2), cov, 0.1), std::invalid_argument);
}

TEST(SpeedMixtureTest, SkippedDensitiesAreExactlyTheOnesBelowTheThreshold) {
  const Gmm g = LineJointGmm(0);
  const SpeedMixture mix(g, 1.0, 99.0, SpeedMixtureParams{});
  const Eigen::VectorXd live = Eigen::VectorXd::Zero(mix.hypotheses());
  Eigen::VectorXd exact(mix.hypotheses()), skipped(mix.hypotheses());
  Eigen::VectorXd scratch(mix.ScratchSize());
  // Half way along the motion the hypotheses' phases spread over the line, so a threshold at
  // the median density splits them.
  const Eigen::VectorXd q = Posture(0, 0.5);
  mix.LogDensities(1.6, q, live, exact, scratch);
  std::vector<double> sorted(exact.data(), exact.data() + exact.size());
  std::sort(sorted.begin(), sorted.end());
  const double threshold = sorted[sorted.size() / 2];
  mix.LogDensities(1.6, q, live, skipped, scratch, threshold);
  int kept = 0;
  for (int k = 0; k < mix.hypotheses(); ++k) {
    if (skipped(k) == -std::numeric_limits<double>::infinity()) {
      EXPECT_LT(exact(k), threshold) << "hypothesis " << k << " was skipped";
    } else {
      EXPECT_EQ(skipped(k), exact(k)) << "hypothesis " << k;
      ++kept;
    }
  }
  EXPECT_GE(kept, mix.hypotheses() / 2) << "every density at or above the threshold is kept";
  // A posture far from every component: all are skipped at once, the live mask respected.
  Eigen::VectorXd far = Eigen::VectorXd::Zero(kDof);
  far(1) = 30.0;
  Eigen::VectorXd some_live = live;
  some_live(0) = -std::numeric_limits<double>::infinity();
  skipped(0) = 7.0;
  mix.LogDensities(1.6, far, live, exact, scratch);
  mix.LogDensities(1.6, far, some_live, skipped, scratch, exact.maxCoeff() + 1.0);
  EXPECT_EQ(skipped(0), 7.0) << "a pruned hypothesis is left untouched";
  for (int k = 1; k < mix.hypotheses(); ++k) {
    EXPECT_EQ(skipped(k), -std::numeric_limits<double>::infinity());
  }
}

TEST(ClassifierTest, PerHypothesisOutliersFloorEverySpeedsDensity) {
  // With the outlier model applied per hypothesis and no pruning, a class's score is the
  // Bayesian average over the speeds of the summed floored densities
  // max(log p_k(x) + log(1 - w), log(w p_bg(x) / phase_end)), and one glitch does not decide.
  constexpr double kWeight = 1e-3;
  const Gmm g0 = LineJointGmm(0), g1 = LineJointGmm(1);
  SpeedMixtureParams p;
  p.prune_nats = 1e9;
  auto robust = std::make_shared<ClassifierModel>(*TwoMixtures(p));
  robust->outliers = {OutlierModel::Pooled({&g0, &g1}, kWeight)};
  robust->outlier_per_hypothesis = true;
  Eigen::VectorXd glitch = Eigen::VectorXd::Zero(kDof);
  glitch(1) = 30.0;
  std::vector<Eigen::VectorXd> seen;
  std::vector<double> times;
  for (int i = 0; i < 20; ++i) {
    seen.push_back(Posture(0, i / 99.0));
    times.push_back(i / 30.0);
    if (i == 15) {
      seen.push_back(glitch);
      times.push_back((i + 0.5) / 30.0);
    }
  }
  MotionClassifier c(robust);
  for (size_t i = 0; i < seen.size(); ++i) c.Update(times[i], seen[i]);
  EXPECT_GT(c.scores()(0), c.scores()(1)) << "the motion decides, not the glitch";
  const OutlierModel& bg = robust->outliers.front();
  for (int cls = 0; cls < 2; ++cls) {
    const SpeedMixture& mix = robust->mixtures[cls];
    Eigen::VectorXd total = mix.log_prior();
    const Eigen::VectorXd live = Eigen::VectorXd::Zero(mix.hypotheses());
    Eigen::VectorXd d(mix.hypotheses()), scratch(mix.ScratchSize());
    for (size_t i = 0; i < seen.size(); ++i) {
      mix.LogDensities(times[i], seen[i], live, d, scratch);
      const double level = std::log(kWeight) + bg.LogDensity(seen[i]) - std::log(99.0);
      for (int k = 0; k < mix.hypotheses(); ++k) {
        total(k) += std::max(d(k) + std::log1p(-kWeight), level);
      }
    }
    const double m = total.maxCoeff();
    EXPECT_NEAR(c.scores()(cls), m + std::log((total.array() - m).exp().sum()), 1e-8)
        << "class " << cls;
  }
}

TEST(ClassifierTest, OutlierModelBoundsWhatOneWildPostureCosts) {
  constexpr double kWeight = 1e-3;
  const Gmm g0 = LineJointGmm(0), g1 = LineJointGmm(1);
  const auto plain = TwoMixtures();
  auto robust = std::make_shared<ClassifierModel>(*plain);
  robust->outliers = {OutlierModel::Pooled({&g0, &g1}, kWeight)};
  // The first 20 of 100 postures of class 0's motion, with and without one wild posture (a
  // tracking glitch far out along DoF 1, class 1's axis) inserted between postures 15 and 16.
  Eigen::VectorXd glitch = Eigen::VectorXd::Zero(kDof);
  glitch(1) = 30.0;
  auto play = [&](const std::shared_ptr<const ClassifierModel>& m, bool with_glitch) {
    MotionClassifier c(m);
    for (int i = 0; i < 20; ++i) {
      c.Update(i / 30.0, Posture(0, i / 99.0));
      if (with_glitch && i == 15) c.Update((i + 0.5) / 30.0, glitch);
    }
    return c.scores();
  };
  const Eigen::VectorXd plain_clean = play(plain, false), plain_glitch = play(plain, true);
  const Eigen::VectorXd robust_clean = play(robust, false), robust_glitch = play(robust, true);
  EXPECT_GT(plain_clean(0), plain_clean(1));
  EXPECT_GT(plain_glitch(1), plain_glitch(0)) << "without the outlier model one glitch decides";
  EXPECT_GT(robust_glitch(0), robust_glitch(1)) << "with it the motion decides";
  // The true class's postures are far above the outlier level: each only pays about
  // log(1 - w). No score drops by more than that (the outlier term only adds probability).
  EXPECT_NEAR(robust_clean(0) - plain_clean(0), 20.0 * std::log1p(-kWeight), 1e-9);
  for (int c = 0; c < 2; ++c) {
    EXPECT_GE(robust_clean(c) - plain_clean(c), 20.0 * std::log1p(-kWeight) - 1e-9);
  }
  // The glitch itself costs every class exactly the outlier level log(w p_bg(x) / phase_end).
  const double level =
      std::log(kWeight) + robust->outliers.front().LogDensity(glitch) - std::log(99.0);
  MotionClassifier step(robust);
  for (int i = 0; i < 16; ++i) step.Update(i / 30.0, Posture(0, i / 99.0));
  const Eigen::VectorXd before = step.scores();
  step.Update(15.5 / 30.0, glitch);
  for (int c = 0; c < 2; ++c) EXPECT_NEAR(step.scores()(c) - before(c), level, 1e-9);
  // The speed hypotheses are updated as without the outlier model: same phase estimate.
  MotionClassifier step_plain(plain);
  for (int i = 0; i < 16; ++i) step_plain.Update(i / 30.0, Posture(0, i / 99.0));
  step_plain.Update(15.5 / 30.0, glitch);
  EXPECT_EQ(step.PhaseEstimate(), step_plain.PhaseEstimate());
  // One outlier model per class is accepted; other counts and DoF are refused.
  auto per_class = std::make_shared<ClassifierModel>(*plain);
  per_class->outliers = {OutlierModel::Pooled({&g0}, kWeight),
                         OutlierModel::Pooled({&g1}, kWeight)};
  EXPECT_NO_THROW(MotionClassifier{per_class});
  auto three = std::make_shared<ClassifierModel>(*per_class);
  three->outliers.push_back(three->outliers.front());
  EXPECT_THROW(MotionClassifier{three}, std::invalid_argument);
  auto wrong_dof = std::make_shared<ClassifierModel>(*plain);
  wrong_dof->outliers = {
      OutlierModel(Eigen::VectorXd::Zero(2), Eigen::MatrixXd::Identity(2, 2), kWeight)};
  EXPECT_THROW(MotionClassifier{wrong_dof}, std::invalid_argument);
  // The chain's emissions get the same bound.
  auto chains = std::make_shared<ClassifierModel>(*TwoLines());
  chains->outliers = robust->outliers;
  MotionClassifier chain(chains);
  for (int i = 0; i < 20; ++i) {
    chain.Update(0.02 * i, Posture(0, i / 39.0));
    if (i == 15) chain.Update(0.02 * i + 0.01, glitch);
  }
  EXPECT_GT(chain.scores()(0), chain.scores()(1));
}

// A 12-DoF human posture of a reach: the right arm raised and bent by s in [0, 1] along one of
// two directions (direction 0: shoulder Z and elbow; 1: shoulder X), standing at (x, y) facing
// `heading`.
Eigen::VectorXd Reach(int direction, double s, double x = 0.0, double y = 0.0,
                      double heading = 0.0) {
  Eigen::VectorXd q = Eigen::VectorXd::Zero(motion::kHumanDof);
  auto at = [&q](motion::HumanDof d) -> double& { return q(static_cast<int>(d)); };
  at(motion::HumanDof::kPelvisTransX) = x;
  at(motion::HumanDof::kPelvisTransY) = y;
  at(motion::HumanDof::kPelvisTransZ) = 1.0;
  at(motion::HumanDof::kPelvisRotZ) = heading;
  at(motion::HumanDof::kTorsoY) = 0.1 * s;
  if (direction == 0) {
    at(motion::HumanDof::kShoulderZ) = 0.9 * s;
    at(motion::HumanDof::kElbowZ) = 0.6 * s;
  } else {
    at(motion::HumanDof::kShoulderX) = -0.8 * s;
  }
  return q;
}

TEST(HandDisplacementTest, IsZeroAtTheStartAndIndependentOfWhereThePersonStandsAndFaces) {
  const Eigen::VectorXd first = Reach(0, 0.0);
  EXPECT_EQ(HandDisplacementFeature(first, first), Eigen::Vector3d::Zero());
  for (const double s : {0.3, 1.0}) {
    const Eigen::Vector3d d = HandDisplacementFeature(Reach(0, s), first);
    EXPECT_GT(d.norm(), 0.05) << "the hand moves by some centimetres at s = " << s;
    // The same motion elsewhere in the room, facing 0.7 rad to the left: the whole body moved
    // rigidly (pelvis positions rotated about the vertical and shifted, headings turned).
    const double turn = 0.7;
    const Eigen::Vector2d shift(1.5, -2.0);
    const Eigen::Vector3d moved = HandDisplacementFeature(
        Reach(0, s, shift.x(), shift.y(), turn), Reach(0, 0.0, shift.x(), shift.y(), turn));
    EXPECT_LT((moved - d).norm(), 1e-12) << "s = " << s;
  }
  // A step of 0.2 m straight ahead (the person faces `heading`) with the arm still is a
  // displacement of 0.2 m forward in the frame the person started in.
  const double heading = -1.1;
  const Eigen::Vector3d step = HandDisplacementFeature(
      Reach(1, 0.0, 0.2 * std::cos(heading), 0.2 * std::sin(heading), heading),
      Reach(1, 0.0, 0.0, 0.0, heading));
  EXPECT_LT((step - Eigen::Vector3d(0.2, 0.0, 0.0)).norm(), 1e-12) << step.transpose();
  EXPECT_THROW(static_cast<void>(HandDisplacementFeature(Eigen::VectorXd::Zero(3), first)),
               std::invalid_argument);
}

// Posture experts over the 12 DoF (class c along DoF 8 + c) with a hand-displacement companion
// (class c along axis c of the displacement) of weight `weight`; null companion when 0.
std::shared_ptr<const ClassifierModel> PostureWithHand(double weight) {
  auto hand = std::make_shared<ClassifierModel>();
  hand->features = FeatureKind::kHandDisplacement;
  auto m = std::make_shared<ClassifierModel>();
  for (int c = 0; c < 2; ++c) {
    m->mixtures.emplace_back(LineJointGmm(8 + c, motion::kHumanDof), 1.0, 99.0,
                             SpeedMixtureParams{});
    hand->mixtures.emplace_back(LineJointGmm(c), 1.0, 99.0, SpeedMixtureParams{});
  }
  if (weight > 0.0) {
    m->companion = hand;
    m->companion_weight = weight;
  }
  return m;
}

std::shared_ptr<const ClassifierModel> HandOnly() { return PostureWithHand(1.0)->companion; }

TEST(ClassifierTest, CompanionScoresAddWeightedToTheClassScores) {
  constexpr double kWeight = 0.7;
  MotionClassifier both(PostureWithHand(kWeight));
  MotionClassifier posture(PostureWithHand(0.0));
  MotionClassifier hand(HandOnly());
  EXPECT_EQ(both.posture_dof(), motion::kHumanDof);
  EXPECT_EQ(hand.posture_dof(), motion::kHumanDof);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0.0, 0.01);
  for (int i = 0; i < 40; ++i) {
    Eigen::VectorXd q = Reach(i % 2, i / 39.0);
    for (Eigen::Index d = 3; d < q.size(); ++d) q(d) += noise(rng);
    const double t = i / 30.0;
    EXPECT_TRUE(both.Update(t, q));
    posture.Update(t, q);
    hand.Update(t, q);
    const Eigen::VectorXd expected = posture.scores() + kWeight * hand.scores();
    EXPECT_LT((both.scores() - expected).cwiseAbs().maxCoeff(), 1e-9) << "posture " << i;
    EXPECT_NE(hand.scores()(0), 0.0) << "the hand expert must score something";
    if (i == 20) {
      // An exact repeat changes neither part.
      const Eigen::VectorXd before = both.scores();
      EXPECT_FALSE(both.Update(t + 0.01, q));
      EXPECT_EQ(both.scores(), before);
      posture.Update(t + 0.01, q);
      hand.Update(t + 0.01, q);
    }
  }
  // The calibrated posterior is taken of the sum.
  EXPECT_EQ(both.Posterior(), CalibratedPosterior(Calibration{}, both.scores(), 1.0));
  both.Reset();
  EXPECT_EQ(both.scores(), Eigen::VectorXd::Zero(2));
}

TEST(ClassifierTest, CompanionModelsAreValidated) {
  auto expect_rejected = [](std::shared_ptr<const ClassifierModel> m, const std::string& needle) {
    try {
      MotionClassifier c(std::move(m));
      ADD_FAILURE() << "expected std::invalid_argument for " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  for (const double w : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(),
                         std::numeric_limits<double>::infinity()}) {
    auto m = std::make_shared<ClassifierModel>(*PostureWithHand(1.0));
    m->companion_weight = w;
    expect_rejected(m, "companion weight");
  }
  auto nested = std::make_shared<ClassifierModel>(*PostureWithHand(1.0));
  auto inner = std::make_shared<ClassifierModel>(*HandOnly());
  inner->companion = HandOnly();
  inner->companion_weight = 1.0;
  nested->companion = inner;
  expect_rejected(nested, "has a companion itself");
  auto three = std::make_shared<ClassifierModel>(*PostureWithHand(1.0));
  auto hand3 = std::make_shared<ClassifierModel>(*HandOnly());
  hand3->mixtures.emplace_back(LineJointGmm(2), 1.0, 99.0, SpeedMixtureParams{});
  three->companion = hand3;
  expect_rejected(three, "3 classes");
  // Posture features of dof 3 cannot score 12-DoF postures.
  auto small = std::make_shared<ClassifierModel>(*PostureWithHand(1.0));
  auto plain3 = std::make_shared<ClassifierModel>(*HandOnly());
  plain3->features = FeatureKind::kPosture;
  small->companion = plain3;
  expect_rejected(small, "postures of 3 DoF");
  // Hand features need dof-3 experts and no relative DoF; a bad companion says so.
  auto wide = std::make_shared<ClassifierModel>(*PostureWithHand(0.0));
  wide->features = FeatureKind::kHandDisplacement;
  expect_rejected(wide, "dof 3");
  auto relative = std::make_shared<ClassifierModel>(*HandOnly());
  relative->relative_dofs = {0};
  expect_rejected(relative, "relative DoF");
  auto bad_companion = std::make_shared<ClassifierModel>(*PostureWithHand(1.0));
  bad_companion->companion = relative;
  expect_rejected(bad_companion, "companion model: ");
}

TEST(ClassifierTest, BadInputLeavesTheCompanionUnchanged) {
  MotionClassifier a(PostureWithHand(0.5)), b(PostureWithHand(0.5));
  for (int i = 0; i < 10; ++i) {
    a.Update(i / 30.0, Reach(0, i / 19.0));
    b.Update(i / 30.0, Reach(0, i / 19.0));
  }
  Eigen::VectorXd nan = Reach(0, 0.6);
  nan(5) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(a.Update(0.4, nan), std::invalid_argument);
  EXPECT_THROW(a.Update(0.1, Reach(0, 0.6)), std::invalid_argument);
  EXPECT_THROW(a.Update(0.4, Eigen::VectorXd::Zero(3)), std::invalid_argument);
  EXPECT_EQ(a.scores(), b.scores());
  for (int i = 10; i < 20; ++i) {
    a.Update(i / 30.0, Reach(0, i / 19.0));
    b.Update(i / 30.0, Reach(0, i / 19.0));
  }
  EXPECT_EQ(a.scores(), b.scores()) << "the rejected postures left no trace in either part";
}

TEST(ClassifierTest, CopiesOwnTheirCompanionState) {
  MotionClassifier original(PostureWithHand(0.5));
  for (int i = 0; i < 10; ++i) original.Update(i / 30.0, Reach(0, i / 19.0));
  MotionClassifier copy = original;
  MotionClassifier reference(PostureWithHand(0.5));
  for (int i = 0; i < 10; ++i) reference.Update(i / 30.0, Reach(0, i / 19.0));
  for (int i = 10; i < 20; ++i) {
    original.Update(i / 30.0, Reach(0, i / 19.0));
    copy.Update(i / 30.0, Reach(1, i / 19.0));
    reference.Update(i / 30.0, Reach(1, i / 19.0));
  }
  EXPECT_EQ(copy.scores(), reference.scores());
  EXPECT_NE(copy.scores(), original.scores());
  MotionClassifier assigned(PostureWithHand(0.5));
  assigned = copy;
  assigned.Update(1.0, Reach(1, 1.0));
  copy.Update(1.0, Reach(1, 1.0));
  EXPECT_EQ(assigned.scores(), copy.scores());
}

}  // namespace
}  // namespace foresight::prediction
