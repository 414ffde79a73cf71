// Online phase-chain classifier and posterior calibration.
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>
#include <vector>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "core/prediction/calibration.h"
#include "core/prediction/classifier.h"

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
  const Eigen::VectorXd p = CalibratedPosterior(fit, samples[0].scores, samples[0].distinct_postures);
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
    Eigen::VectorXd p = (a * (s.scores.array() - s.scores.maxCoeff())).exp();
    p /= p.sum();
    std::uniform_real_distribution<double> u(0.0, 1.0);
    double r = u(rng);
    s.label = 3;
    for (int c = 0; c < 4; ++c) {
      if ((r -= p(c)) < 0.0) {
        s.label = c;
        break;
      }
    }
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

TEST(CalibrationTest, RejectsBadSamples) {
  EXPECT_THROW((void)FitCalibration({}), std::invalid_argument);
  CalibrationSample s{Eigen::VectorXd::Zero(3), 4, 3};
  EXPECT_THROW((void)FitCalibration({s}), std::invalid_argument);
  EXPECT_THROW((void)CalibratedPosterior(Calibration{}, Eigen::VectorXd::Zero(3), 0),
               std::invalid_argument);
}

// A joint [phase, q] GMM whose components lie along DoF `axis` (q_axis = phase / 99), the shape
// of a trained class model.
Gmm LineJointGmm(int axis) {
  constexpr int kComponents = 8;
  Eigen::VectorXd w = Eigen::VectorXd::Constant(kComponents, 1.0 / kComponents);
  Eigen::MatrixXd mu = Eigen::MatrixXd::Zero(1 + kDof, kComponents);
  std::vector<Eigen::MatrixXd> cov;
  for (int m = 0; m < kComponents; ++m) {
    mu(0, m) = 99.0 * m / (kComponents - 1);
    mu(1 + axis, m) = mu(0, m) / 99.0;
    Eigen::MatrixXd s = 0.002 * Eigen::MatrixXd::Identity(1 + kDof, 1 + kDof);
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

TEST(SpeedMixtureTest, VectorisedDensityMatchesTheGmmForAnyComponentCount) {
  // Random full covariances and 1..6 components (padding lanes of the component layout).
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int k_count = 1; k_count <= 6; ++k_count) {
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
    SpeedMixtureParams p;
    p.covariance_floor = 0.0;
    const SpeedMixture mix(g, 1.0, 99.0, p);
    Eigen::VectorXd live = Eigen::VectorXd::Zero(mix.hypotheses());
    Eigen::VectorXd out(mix.hypotheses()), scratch(mix.ScratchSize());
    Eigen::VectorXd q(kDof);
    for (int d = 0; d < kDof; ++d) q(d) = 0.2 * n01(rng);
    mix.LogDensities(1.3, q, live, out, scratch);
    for (int k = 0; k < mix.hypotheses(); ++k) {
      Eigen::VectorXd x(1 + kDof);
      x << mix.Phase(k, 1.3), q;
      EXPECT_NEAR(out(k), g.LogDensity(x), 1e-9) << k_count << " components, hypothesis " << k;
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

}  // namespace
}  // namespace foresight::prediction
