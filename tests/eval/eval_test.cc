// Evaluation metrics, time warp, leave-one-out and holdout, bundle calibration storage.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/eval/evaluation.h"
#include "core/model/bundle.h"
#include "core/model/recognizer.h"
#include "core/model/training.h"
#include "core/motion/library.h"

namespace foresight::eval {
namespace {

// Three classes from a shared rest posture: the arm swings forward, sideways or up, with
// trial-to-trial noise and a varying onset (as in real recordings).
motion::MotionLibrary SmallLibrary(int per_class = 6, uint64_t seed = 5) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::uniform_real_distribution<double> onset(0.05, 0.2);
  motion::MotionLibrary lib;
  lib.path = "small";
  const Eigen::VectorXd rest = (Eigen::VectorXd(12) << -0.18, -1.83, 0.76, 1.25, 0.1, 0.03, 0.0,
                                1.33, -0.18, -0.37, 0.1, 0.4)
                                   .finished();
  for (int c = 0; c < 3; ++c) {
    motion::MotionClass mc;
    mc.name = "class_" + std::to_string(c);
    for (int n = 0; n < per_class; ++n) {
      const double t0 = onset(rng);
      motion::Trajectory t;
      t.time = Eigen::VectorXd::LinSpaced(100, 0, 99);
      t.q.resize(12, 100);
      for (int i = 0; i < 100; ++i) {
        const double s = std::clamp((i / 99.0 - t0) / (1.0 - t0), 0.0, 1.0);
        const double phase = s * s * s * (10 - 15 * s + 6 * s * s);
        Eigen::VectorXd q = rest;
        q(7) -= (c == 2 ? 1.2 : 0.6) * phase;
        q(8) += (c == 0 ? 0.6 : c == 1 ? -0.5 : 0.0) * phase;
        q(11) += 0.5 * phase;
        for (int d = 0; d < 12; ++d) q(d) += noise(rng);
        t.q.col(i) = q;
      }
      t.source = mc.name + " #" + std::to_string(n);
      mc.trajectories.push_back(t);
    }
    lib.classes.push_back(mc);
  }
  return lib;
}

EvalParams SmallParams() {
  EvalParams p;
  p.gmm.components = 4;
  p.gmm.seed = 2;
  p.calibration_folds = 3;
  // The automatic phase scale and the authors' EM floor, which these small libraries suit.
  p.classifier.time_scale = 0.0;
  p.classifier.covariance_floor = prediction::GmmFitParams().covariance_floor;
  return p;
}

TEST(Metrics, KnownValues) {
  // Two samples, two classes: one right with 0.8, one wrong with 0.6.
  Eigen::MatrixXd p(2, 2);
  p << 0.8, 0.2, 0.4, 0.6;
  const FractionMetrics m = ComputeMetrics(p, {0, 0});
  EXPECT_DOUBLE_EQ(m.recognition, 0.5);
  // Bins: 0.8 (acc 1) and 0.6 (acc 0): ECE = 0.5 * 0.2 + 0.5 * 0.6.
  EXPECT_NEAR(m.ece, 0.4, 1e-12);
  // Brier: (0.2^2 + 0.2^2 + 0.6^2 + 0.6^2) / 2.
  EXPECT_NEAR(m.brier, 0.4, 1e-12);
  EXPECT_NEAR(m.nll, -(std::log(0.8) + std::log(0.4)) / 2, 1e-12);
}

// The ECE floor is the ECE a perfectly calibrated predictor with these posteriors would show:
// 0 for certain predictions, and the measured ECE of labels that really are drawn from the
// posteriors lands near it, while a miscalibrated set sits well above it.
TEST(Metrics, EceFloorIsTheSamplingNoiseOfACalibratedPredictor) {
  Eigen::MatrixXd certain(3, 2);
  certain << 1.0, 0.0, 0.0, 1.0, 1.0, 0.0;
  EXPECT_DOUBLE_EQ(ComputeMetrics(certain, {0, 1, 0}).ece_floor, 0.0);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const int n = 400;
  Eigen::MatrixXd p(n, 3);
  std::vector<int> drawn(n), wrong(n);
  for (int i = 0; i < n; ++i) {
    const double top = 0.4 + 0.55 * unit(rng);
    p.row(i) << top, 0.6 * (1.0 - top), 0.4 * (1.0 - top);
    const double u = unit(rng);
    drawn[i] = u < p(i, 0) ? 0 : u < p(i, 0) + p(i, 1) ? 1 : 2;
    wrong[i] = unit(rng) < 0.5 * top ? 0 : 1;  // half as often right as claimed
  }
  const FractionMetrics calibrated = ComputeMetrics(p, drawn);
  EXPECT_GT(calibrated.ece_floor, 0.005);
  EXPECT_LT(calibrated.ece_floor, 0.1);
  EXPECT_LT(calibrated.ece, 3.0 * calibrated.ece_floor);
  const FractionMetrics bad = ComputeMetrics(p, wrong);
  EXPECT_DOUBLE_EQ(bad.ece_floor, calibrated.ece_floor) << "the floor ignores the labels";
  EXPECT_GT(bad.ece, 5.0 * bad.ece_floor);

  // The draws behind the floor make a test: labels really drawn from the posteriors are not
  // rejected, labels half as often right as claimed are, by every draw.
  ASSERT_EQ(calibrated.ece_null.size(), 200u);
  double mean = 0.0;
  for (const double d : calibrated.ece_null) mean += d / 200.0;
  EXPECT_NEAR(mean, calibrated.ece_floor, 1e-12);
  EXPECT_GT(calibrated.ece_p, 0.05);
  EXPECT_LE(calibrated.ece_p, 1.0);
  EXPECT_DOUBLE_EQ(bad.ece_p, 0.0);
  EXPECT_EQ(bad.ece_null, calibrated.ece_null);
}

// The curve's test takes the worst fraction against the worst of each draw over the fractions,
// the draws lining up across fractions (one uniform per trajectory and draw).
TEST(Metrics, WorstEceIsTestedAgainstTheWorstOfEachDraw) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const int n = 300;
  const auto posteriors = [&](double low, double high) {
    Eigen::MatrixXd p(n, 2);
    for (int i = 0; i < n; ++i) {
      const double top = low + (high - low) * unit(rng);
      p.row(i) << top, 1.0 - top;
    }
    return p;
  };
  const auto drawn = [&](const Eigen::MatrixXd& p) {
    std::vector<int> y(n);
    for (int i = 0; i < n; ++i) y[i] = unit(rng) < p(i, 0) ? 0 : 1;
    return y;
  };
  const Eigen::MatrixXd early = posteriors(0.5, 0.8), late = posteriors(0.7, 1.0);
  EvalResult r;
  r.rows = {ComputeMetrics(early, drawn(early)), ComputeMetrics(late, drawn(late))};
  r.rows[0].fraction = 0.5;
  r.rows[1].fraction = 1.0;
  const WorstEceTest calibrated = TestWorstEce(r);
  EXPECT_DOUBLE_EQ(calibrated.worst_ece, std::max(r.rows[0].ece, r.rows[1].ece));
  EXPECT_DOUBLE_EQ(calibrated.fraction, r.rows[0].ece > r.rows[1].ece ? 0.5 : 1.0);
  ASSERT_EQ(calibrated.null.size(), 200u);
  EXPECT_TRUE(std::is_sorted(calibrated.null.begin(), calibrated.null.end()));
  for (size_t d = 0; d < 200; ++d) {
    EXPECT_GE(calibrated.null.back(), std::max(r.rows[0].ece_null[d], r.rows[1].ece_null[d]));
  }
  EXPECT_GT(calibrated.null.front(), 0.0);
  EXPECT_GT(calibrated.p, 0.05);
  // The test is harder to pass than either fraction's own: the worst of two draws is larger.
  double mean_worst = 0.0;
  for (const double d : calibrated.null) mean_worst += d / 200.0;
  EXPECT_GT(mean_worst, std::max(r.rows[0].ece_floor, r.rows[1].ece_floor));

  // Late labels always wrong where the top class claims 0.7-1: rejected by every draw.
  r.rows[1] = ComputeMetrics(late, std::vector<int>(n, 1));
  r.rows[1].fraction = 1.0;
  const WorstEceTest wrong = TestWorstEce(r);
  EXPECT_DOUBLE_EQ(wrong.fraction, 1.0);
  EXPECT_DOUBLE_EQ(wrong.p, 0.0);
  EXPECT_EQ(wrong.null, calibrated.null) << "the draws ignore the labels";

  r.rows[1].ece_null.pop_back();
  EXPECT_THROW((void)TestWorstEce(r), std::invalid_argument);
  EXPECT_THROW((void)TestWorstEce(EvalResult{}), std::invalid_argument);
  r.rows[0].ece_null.clear();
  r.rows[1].ece_null.clear();
  EXPECT_THROW((void)TestWorstEce(r), std::invalid_argument);
}

TEST(Metrics, TiesAreErrors) {
  Eigen::MatrixXd p(1, 2);
  p << 0.5, 0.5;
  EXPECT_DOUBLE_EQ(ComputeMetrics(p, {0}).recognition, 0.0);
  EXPECT_THROW((void)ComputeMetrics(p, {2}), std::invalid_argument);
  EXPECT_THROW((void)ComputeMetrics(p, {0, 1}), std::invalid_argument);
}

TEST(TimeWarp, ResamplesToTheWarpedLengthAtTheSameRate) {
  const motion::MotionLibrary lib = SmallLibrary();
  const motion::Trajectory& t = lib.classes[0].trajectories[0];
  const motion::Trajectory slow = TimeWarp(t, 1.33);
  const motion::Trajectory fast = TimeWarp(t, 0.75);
  EXPECT_EQ(slow.size(), 133);
  EXPECT_EQ(fast.size(), 75);
  EXPECT_DOUBLE_EQ(slow.time(1) - slow.time(0), t.time(1) - t.time(0));
  EXPECT_NEAR((slow.q.col(0) - t.q.col(0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((slow.q.col(132) - t.q.col(99)).norm(), 0.0, 1e-12);
  EXPECT_THROW((void)TimeWarp(t, 0.0), std::invalid_argument);
  EXPECT_THROW((void)TimeWarp(t, 0.01), std::invalid_argument);
}

TEST(LeaveOneOut, RecognisesSeparableClassesAndWritesTheTable) {
  const motion::MotionLibrary lib = SmallLibrary();
  const EvalResult r = RunLeaveOneOut(lib, SmallParams());
  ASSERT_EQ(r.rows.size(), 20u);
  EXPECT_EQ(r.trajectories, 18);
  EXPECT_NEAR(r.rows.front().fraction, 0.05, 1e-12);
  EXPECT_NEAR(r.rows.back().fraction, 1.0, 1e-12);
  EXPECT_GE(r.rows.back().recognition, 0.95);
  EXPECT_TRUE(r.calibration.calibrated);
  EXPECT_DOUBLE_EQ(r.classifier.outlier_weight, model::ClassifierConfig().outlier_weight);
  EXPECT_GT(r.classifier.time_scale, 0.0) << "the automatic scale, as used";
  EXPECT_GT(r.classifier.speed.index_rate, 0.0) << "measured on the library";
  for (const FractionMetrics& m : r.rows) {
    EXPECT_GE(m.ece, 0.0);
    EXPECT_LE(m.ece, 1.0);
    EXPECT_LE(m.brier, 2.0);
  }
  std::ostringstream csv;
  WriteCsv(r, csv);
  std::istringstream lines(csv.str());
  std::string line;
  std::getline(lines, line);
  EXPECT_EQ(line.rfind("fraction,recognition,ece,brier", 0), 0u);
  int rows = 0;
  while (std::getline(lines, line)) ++rows;
  EXPECT_EQ(rows, 20);
  std::ostringstream svg;
  WriteSvg(r, "test <chart>", {{"peer", {0.4}, {0.46}}}, svg);
  EXPECT_NE(svg.str().find("<svg"), std::string::npos);
  EXPECT_NE(svg.str().find("&lt;chart&gt;"), std::string::npos);
  EXPECT_NE(svg.str().find("polyline"), std::string::npos);
  EXPECT_NE(svg.str().find("ECE if calibrated"), std::string::npos) << "the draws' band";
}

// Every test trajectory's outcome is recorded once, and the rows are exactly what the outcomes
// summarise; the outcomes CSV has one line per run, trajectory and fraction.
TEST(LeaveOneOut, OutcomesAreWhatTheRowsSummarise) {
  const motion::MotionLibrary lib = SmallLibrary();
  const EvalResult r = RunLeaveOneOut(lib, SmallParams());
  EXPECT_EQ(r.seed, 2u);
  EXPECT_EQ(r.class_names, (std::vector<std::string>{"class_0", "class_1", "class_2"}));
  ASSERT_EQ(r.outcomes.size(), 18u);
  std::set<std::pair<int, int>> seen;
  for (const TrajectoryOutcome& o : r.outcomes) {
    EXPECT_TRUE(seen.insert({o.label, o.index}).second) << "trajectory recorded twice";
    EXPECT_EQ(o.source, lib.classes[o.label].trajectories[o.index].source);
    ASSERT_EQ(o.predicted.size(), r.rows.size());
    ASSERT_EQ(o.posterior.size(), r.rows.size());
    for (const Eigen::VectorXd& p : o.posterior) {
      ASSERT_EQ(p.size(), 3);
      EXPECT_NEAR(p.sum(), 1.0, 1e-9);
    }
    // The raw scores the posterior came from: the prediction is their strict argmax, and the
    // calibration coordinates only grow as more of the motion is seen.
    EXPECT_GE(o.fold, 0);
    EXPECT_LT(o.fold, 3);
    ASSERT_EQ(o.scores.size(), r.rows.size());
    ASSERT_EQ(o.postures.size(), r.rows.size());
    ASSERT_EQ(o.progress.size(), r.rows.size());
    for (size_t f = 0; f < r.rows.size(); ++f) {
      ASSERT_EQ(o.scores[f].size(), 3);
      Eigen::Index top = 0;
      const double best = o.scores[f].maxCoeff(&top);
      const bool tie = (o.scores[f].array() == best).count() > 1;
      EXPECT_EQ(o.predicted[f], tie ? -1 : static_cast<int>(top));
      EXPECT_GE(o.postures[f], 1);
      EXPECT_GE(o.progress[f], 1.0);
      if (f > 0) {
        EXPECT_GE(o.postures[f], o.postures[f - 1]);
        EXPECT_GE(o.progress[f], o.progress[f - 1]);
      }
    }
  }
  int wrong = 0;
  for (size_t f = 0; f < r.rows.size(); ++f) {
    int correct = 0;
    double brier = 0.0;
    for (const TrajectoryOutcome& o : r.outcomes) {
      correct += o.predicted[f] == o.label;
      Eigen::VectorXd target = Eigen::VectorXd::Zero(3);
      target(o.label) = 1.0;
      brier += (o.posterior[f] - target).squaredNorm();
    }
    wrong += 18 - correct;
    EXPECT_DOUBLE_EQ(r.rows[f].recognition, correct / 18.0) << "fraction " << r.rows[f].fraction;
    EXPECT_NEAR(r.rows[f].brier, brier / 18.0, 1e-12) << "fraction " << r.rows[f].fraction;
  }
  EXPECT_GT(wrong, 0) << "early fractions should hold errors for the CSV to show";

  EvalParams other = SmallParams();
  other.gmm.seed = 3;
  const EvalResult r3 = RunLeaveOneOut(lib, other);
  EXPECT_EQ(CombineSeeds({r}).outcomes.size(), 18u);
  EXPECT_TRUE(CombineSeeds({r, r3}).outcomes.empty()) << "a mean of seeds has no outcomes";
  std::ostringstream csv;
  WriteOutcomesCsv({r, r3}, csv);
  std::istringstream lines(csv.str());
  std::string line;
  std::getline(lines, line);
  EXPECT_EQ(line,
            "seed,class,trajectory,index,fraction,predicted,correct,confidence,p_true,p_class_0,"
            "p_class_1,p_class_2,fold,postures,progress,score_class_0,score_class_1,score_class_2");
  int rows = 0, seed3 = 0, correct_rows = 0;
  while (std::getline(lines, line)) {
    ++rows;
    seed3 += line.rfind("3,", 0) == 0;
    std::vector<std::string> cells;
    std::istringstream fields(line);
    for (std::string cell; std::getline(fields, cell, ',');) cells.push_back(cell);
    ASSERT_EQ(cells.size(), 18u) << line;
    const bool correct = cells[5] == cells[1];
    EXPECT_EQ(cells[6], correct ? "1" : "0") << line;
    correct_rows += correct;
    const int label = cells[1].back() - '0';
    EXPECT_EQ(cells[8], cells[9 + label]) << "p_true is the true class's column: " << line;
  }
  EXPECT_EQ(rows, 2 * 18 * 20);
  EXPECT_EQ(seed3, 18 * 20);
  EXPECT_LT(correct_rows, rows);

  // Names holding a comma are quoted; runs that do not match are refused.
  EvalResult quoted = r;
  quoted.class_names[0] = "reach, left";
  std::ostringstream q;
  WriteOutcomesCsv({quoted}, q);
  EXPECT_NE(q.str().find(",\"p_reach, left\","), std::string::npos);
  EXPECT_NE(q.str().find("\n2,\"reach, left\",class_0 #0,0,0.05,"), std::string::npos);
  EXPECT_THROW(WriteOutcomesCsv({r, quoted}, q), std::invalid_argument);
  EvalResult truncated = quoted;
  truncated.outcomes.front().scores.pop_back();
  EXPECT_THROW(WriteOutcomesCsv({truncated}, q), std::invalid_argument);
  EXPECT_THROW(WriteOutcomesCsv({}, q), std::invalid_argument);
}

TEST(CombineSeeds, AveragesTheMetricsAndReportsTheRecognitionSpread) {
  const auto run = [](std::vector<double> recognition, double ece, double seconds) {
    EvalResult r;
    r.trajectories = 10;
    r.classes = 2;
    r.seconds = seconds;
    r.calibration.fitted_samples = static_cast<int>(seconds);
    for (size_t f = 0; f < recognition.size(); ++f) {
      FractionMetrics m;
      m.fraction = 0.5 * static_cast<double>(f + 1);
      m.recognition = m.recognition_min = m.recognition_max = recognition[f];
      m.ece = ece;
      m.brier = 2.0 * ece;
      m.trajectories = 10;
      r.rows.push_back(m);
    }
    return r;
  };
  const EvalResult one = CombineSeeds({run({0.5, 0.9}, 0.1, 1.0)});
  EXPECT_EQ(one.rows[0].seeds, 1);
  EXPECT_DOUBLE_EQ(one.rows[0].recognition_sd, 0.0);
  EXPECT_DOUBLE_EQ(one.rows[1].recognition_max, 0.9);

  const EvalResult c = CombineSeeds(
      {run({0.5, 0.9}, 0.1, 1.0), run({0.7, 0.9}, 0.3, 2.0), run({0.6, 0.6}, 0.2, 4.0)});
  ASSERT_EQ(c.rows.size(), 2u);
  EXPECT_NEAR(c.rows[0].recognition, 0.6, 1e-12);
  EXPECT_NEAR(c.rows[0].recognition_sd, 0.1, 1e-12);
  EXPECT_DOUBLE_EQ(c.rows[0].recognition_min, 0.5);
  EXPECT_DOUBLE_EQ(c.rows[0].recognition_max, 0.7);
  EXPECT_NEAR(c.rows[1].recognition, 0.8, 1e-12);
  EXPECT_NEAR(c.rows[1].recognition_sd, std::sqrt(0.03), 1e-12);  // (0.01 + 0.01 + 0.04) / 2
  EXPECT_DOUBLE_EQ(c.rows[1].recognition_min, 0.6);
  EXPECT_NEAR(c.rows[1].ece, 0.2, 1e-12);
  EXPECT_NEAR(c.rows[1].brier, 0.4, 1e-12);
  EXPECT_EQ(c.rows[1].seeds, 3);
  EXPECT_EQ(c.rows[1].trajectories, 10);
  EXPECT_DOUBLE_EQ(c.seconds, 7.0);
  EXPECT_EQ(c.calibration.fitted_samples, 1) << "the first run's calibration";

  std::ostringstream csv;
  WriteCsv(c, csv);
  std::istringstream lines(csv.str());
  std::string header, row;
  std::getline(lines, header);
  std::getline(lines, row);
  EXPECT_EQ(header.substr(header.rfind("ece_floor")),
            "ece_floor,recognition_sd,recognition_min,recognition_max,seeds,ece_p");
  EXPECT_EQ(row.substr(row.size() - 26), "0.1000,0.5000,0.7000,3,nan") << "no draws: no test";
  std::ostringstream svg;
  WriteSvg(c, "three seeds", {}, svg);
  EXPECT_NE(svg.str().find("<polygon"), std::string::npos) << "the seeds' band";
  EXPECT_NE(svg.str().find("mean of 3 seeds"), std::string::npos);
  std::ostringstream single;
  WriteSvg(one, "one seed", {}, single);
  EXPECT_EQ(single.str().find("<polygon"), std::string::npos) << "no seeds' band and no draws";
  EXPECT_EQ(single.str().find("ECE if calibrated"), std::string::npos);

  EXPECT_THROW((void)CombineSeeds({}), std::invalid_argument);
  EvalResult other = run({0.5, 0.9}, 0.1, 1.0);
  other.trajectories = 11;
  EXPECT_THROW((void)CombineSeeds({run({0.5, 0.9}, 0.1, 1.0), other}), std::invalid_argument);
  EXPECT_THROW((void)CombineSeeds({run({0.5, 0.9}, 0.1, 1.0), run({0.5}, 0.1, 1.0)}),
               std::invalid_argument);
  EvalResult shifted = run({0.5, 0.9}, 0.1, 1.0);
  shifted.rows[1].fraction = 0.8;
  EXPECT_THROW((void)CombineSeeds({run({0.5, 0.9}, 0.1, 1.0), shifted}), std::invalid_argument);

  // The calibrated draws are averaged draw by draw, and the mean ECE is tested against them.
  EvalResult a = run({0.5}, 0.1, 1.0), b = run({0.5}, 0.3, 1.0);
  a.rows[0].ece_null = {0.05, 0.30, 0.10};
  b.rows[0].ece_null = {0.15, 0.10, 0.30};
  const EvalResult ab = CombineSeeds({a, b});
  ASSERT_EQ(ab.rows[0].ece_null.size(), 3u);
  EXPECT_NEAR(ab.rows[0].ece_null[0], 0.10, 1e-12);
  EXPECT_NEAR(ab.rows[0].ece_null[1], 0.20, 1e-12);
  EXPECT_NEAR(ab.rows[0].ece_null[2], 0.20, 1e-12);
  EXPECT_NEAR(ab.rows[0].ece_p, 2.0 / 3.0, 1e-12) << "mean ECE 0.2: two of three draws reach it";
  b.rows[0].ece_null.pop_back();
  EXPECT_THROW((void)CombineSeeds({a, b}), std::invalid_argument);
}

TEST(LeaveOneOut, DeterministicAcrossThreadCounts) {
  const motion::MotionLibrary lib = SmallLibrary(4);
  EvalParams one = SmallParams();
  one.threads = 1;
  const EvalResult a = RunLeaveOneOut(lib, one);
  const EvalResult b = RunLeaveOneOut(lib, SmallParams());
  for (size_t f = 0; f < a.rows.size(); ++f) {
    EXPECT_DOUBLE_EQ(a.rows[f].recognition, b.rows[f].recognition);
    EXPECT_DOUBLE_EQ(a.rows[f].brier, b.rows[f].brier);
  }
}

TEST(LeaveOneOut, RejectsBadParamsAndLibraries) {
  const motion::MotionLibrary lib = SmallLibrary(3);
  EvalParams p = SmallParams();
  p.time_warp = -1.0;
  EXPECT_THROW((void)RunLeaveOneOut(lib, p), std::invalid_argument);
  p = SmallParams();
  p.fractions = {0.0};
  EXPECT_THROW((void)RunLeaveOneOut(lib, p), std::invalid_argument);
  p = SmallParams();
  p.classifier.outlier_weight = 1.0;
  EXPECT_THROW((void)RunLeaveOneOut(lib, p), std::invalid_argument);
  for (const double bad :
       {-0.1, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    p = SmallParams();
    p.classifier.hand_weight = bad;
    EXPECT_THROW((void)RunLeaveOneOut(lib, p), std::invalid_argument) << bad;
  }
  p = SmallParams();
  p.classifier.hand_components = 0;
  EXPECT_THROW((void)RunLeaveOneOut(lib, p), std::invalid_argument);
  motion::MotionLibrary one = lib;
  one.classes.resize(1);
  EXPECT_THROW((void)RunLeaveOneOut(one, SmallParams()), std::invalid_argument);
}

// The hand companion takes part in every fold (the scores change) without hurting separable
// classes, and its weight is reported.
TEST(LeaveOneOut, HandCompanionScoresEveryFold) {
  const motion::MotionLibrary lib = SmallLibrary(5);
  EvalParams off = SmallParams();
  off.classifier.hand_weight = 0.0;
  EvalParams on = SmallParams();
  on.classifier.hand_weight = 0.5;
  on.classifier.hand_components = 3;
  const EvalResult a = RunLeaveOneOut(lib, off);
  const EvalResult b = RunLeaveOneOut(lib, on);
  EXPECT_EQ(a.classifier.hand_weight, 0.0);
  EXPECT_EQ(b.classifier.hand_weight, 0.5);
  double brier_change = 0.0;
  for (size_t f = 0; f < a.rows.size(); ++f) {
    brier_change = std::max(brier_change, std::abs(a.rows[f].brier - b.rows[f].brier));
  }
  EXPECT_GT(brier_change, 1e-6) << "the hand expert must change the posteriors";
  EXPECT_GE(b.rows.back().recognition, 0.9);
}

// The settings a bundle stores reach the classifier it serves: the scorer's experts, the
// outlier models, the progress step, the calibration; a holdout scores with that calibration.
TEST(Bundle, ServesTheStoredClassifierSettings) {
  const motion::MotionLibrary lib = SmallLibrary(4);
  model::TrainingParams tp;
  tp.gmm.components = 4;
  tp.threads = 2;
  tp.classifier.calibrate = false;
  const std::shared_ptr<const model::MotionModel> m = model::TrainMotionModel(lib, tp);
  EXPECT_FALSE(model::ParseBundle(model::SerializeBundle(*m))->info().calibration.calibrated);
  model::ModelInfo info = m->info();
  model::ClassifierConfig& s = info.classifier;
  s.chain.states = 17;
  s.chain.nominal_postures = 42.5;
  info.calibration.calibrated = true;
  info.calibration.log_scale = -3.25;
  info.calibration.count_exponent = 0.5;
  info.calibration.uniform_mix = 0.05;
  info.calibration.key = prediction::CalibrationKey::kProgress;
  s.scorer = prediction::ScorerKind::kBoth;
  s.speed.hypotheses = 7;
  s.speed.index_rate = 12.5;
  s.speed.prior_log_sd = 0.2;
  s.progress_step = 0.015;
  s.outlier_weight = 0.003;
  s.outlier_per_class = true;
  s.outlier_per_hypothesis = false;
  const model::MotionModel with(info, m->human_model().params(), m->grid(), m->classes());
  const auto back = model::ParseBundle(model::SerializeBundle(with));
  const model::ClassifierConfig& k = back->info().classifier;
  EXPECT_EQ(k.chain.states, 17);
  EXPECT_DOUBLE_EQ(k.chain.nominal_postures, 42.5);
  EXPECT_DOUBLE_EQ(back->info().calibration.log_scale, -3.25);
  EXPECT_DOUBLE_EQ(back->info().calibration.uniform_mix, 0.05);
  EXPECT_EQ(back->info().calibration.key, prediction::CalibrationKey::kProgress);
  EXPECT_EQ(k.scorer, prediction::ScorerKind::kBoth);
  EXPECT_EQ(k.speed.hypotheses, 7);
  EXPECT_DOUBLE_EQ(k.speed.index_rate, 12.5);
  EXPECT_DOUBLE_EQ(k.speed.prior_log_sd, 0.2);
  EXPECT_DOUBLE_EQ(k.progress_step, 0.015);
  EXPECT_DOUBLE_EQ(k.outlier_weight, 0.003);
  EXPECT_TRUE(k.outlier_per_class);
  EXPECT_FALSE(k.outlier_per_hypothesis);
  {
    const std::shared_ptr<const prediction::ClassifierModel> cm = model::ClassifierFromModel(*back);
    EXPECT_DOUBLE_EQ(cm->progress_step, 0.015);
    EXPECT_EQ(cm->chains.size(), 3u) << "kBoth: a chain per class";
    EXPECT_EQ(cm->mixtures.size(), 3u) << "kBoth: a speed mixture per class";
    ASSERT_EQ(cm->outliers.size(), 3u) << "one per class";
    EXPECT_DOUBLE_EQ(cm->outliers[2].weight(), 0.003);
    EXPECT_FALSE(cm->outlier_per_hypothesis);
    model::ModelInfo per_hypothesis = back->info();
    per_hypothesis.classifier.outlier_per_hypothesis = true;
    EXPECT_TRUE(
        model::ClassifierFromModel(
            model::MotionModel(per_hypothesis, m->human_model().params(), m->grid(), m->classes()))
            ->outlier_per_hypothesis);
    model::ModelInfo off = back->info();
    off.classifier.outlier_weight = 0.0;
    const model::MotionModel without(off, m->human_model().params(), m->grid(), m->classes());
    EXPECT_TRUE(model::ClassifierFromModel(without)->outliers.empty());
  }
  // A progress key without a progress step is refused.
  info.classifier.progress_step = 0.0;
  EXPECT_THROW(model::MotionModel(info, m->human_model().params(), m->grid(), m->classes()),
               std::invalid_argument);
  // Holdout on its own training library uses the stored calibration.
  const EvalResult r = RunHoldout(*back, lib, SmallParams());
  EXPECT_EQ(r.trajectories, 12);
  EXPECT_EQ(r.seed, back->info().seed);
  ASSERT_EQ(r.outcomes.size(), 12u);
  EXPECT_EQ(r.outcomes.back().label, 2);
  EXPECT_EQ(r.outcomes.back().index, 3);
  EXPECT_EQ(r.outcomes.back().source, lib.classes[2].trajectories[3].source);
  EXPECT_DOUBLE_EQ(r.calibration.log_scale, -3.25);
  EXPECT_EQ(r.classifier.chain.states, 17) << "the bundle's settings, as used";
  EXPECT_GE(r.rows.back().recognition, 0.9);
}

// Training stores classifier GMMs on relative pelvis features and measured settings; the
// approximate leave-one-out calibration agrees with the exact one (EM refits) within a factor 2
// in the score multiplier, and the served classifier uses the relative features.
TEST(CalibrateClassifier, ApproximateLeaveOneOutMatchesTheExactOne) {
  const motion::MotionLibrary lib = SmallLibrary(8);
  model::TrainingParams tp;
  tp.gmm.components = 4;
  tp.gmm.seed = 2;
  tp.threads = 2;
  // As few hand Gaussians as posture ones for 8 motions a class: with 10-20 of them each one
  // rests on a trajectory or two, and removing one trajectory's moments (the approximation)
  // no longer resembles refitting without it.
  tp.classifier.hand_components = 4;
  // Knot scales are compared at posture counts (a progress key places its knots differently on
  // the two score sets, and its early scales trade off against the mixes).
  tp.classifier.calibration_key = prediction::CalibrationKey::kDistinctPostures;
  const std::shared_ptr<const model::MotionModel> m = model::TrainMotionModel(lib, tp);
  EXPECT_EQ(m->info().classifier.relative_dofs, model::DefaultRelativeDofs());
  EXPECT_NEAR(m->info().classifier.speed.index_rate, 30.0, 1e-9)
      << "index-only motions of 100 samples at the nominal 30 Hz";
  const prediction::Calibration& fast = m->info().calibration;
  ASSERT_TRUE(fast.calibrated);
  EXPECT_FALSE(fast.knot_postures.empty());
  EXPECT_EQ(fast.fitted_samples, 24 * 20);
  EXPECT_LT(fast.fitted_nll, std::log(3.0)) << "better than uniform";
  EvalParams p = SmallParams();
  p.classifier = tp.classifier;
  const EvalResult exact = RunLeaveOneOut(lib, p);
  // Both fits explain their scores about equally well.
  EXPECT_NEAR(fast.fitted_nll, exact.calibration.fitted_nll, 0.25 * exact.calibration.fitted_nll);
  // Scales where the motion is under way (in the rest prefix, n = 10, the posterior is near
  // uniform and the scale trades off against the mix, so it is not identified).
  for (const int n : {40, 90}) {
    const double ratio =
        prediction::CalibrationScale(fast, n) / prediction::CalibrationScale(exact.calibration, n);
    EXPECT_GT(ratio, 0.5) << "n = " << n;
    EXPECT_LT(ratio, 2.0) << "n = " << n;
  }
  // The served classifier: relative features, the stored calibration, after a bundle round trip.
  const auto back = model::ParseBundle(model::SerializeBundle(*m));
  const auto cm = model::ClassifierFromModel(*back);
  EXPECT_EQ(cm->relative_dofs, model::DefaultRelativeDofs());
  EXPECT_EQ(cm->calibration.knot_scales, fast.knot_scales);
  // The hand expert of the trained bundle is served as the classifier's companion.
  ASSERT_TRUE(cm->companion);
  EXPECT_DOUBLE_EQ(cm->companion_weight, tp.classifier.hand_weight);
  EXPECT_EQ(cm->companion->features, prediction::FeatureKind::kHandDisplacement);
  ASSERT_EQ(cm->companion->mixtures.size(), 3u);
  for (const prediction::SpeedMixture& mix : cm->companion->mixtures) {
    EXPECT_EQ(mix.hypotheses(), (back->info().classifier.speed.hypotheses + 1) / 2)
        << "half the speed grid";
  }
  EXPECT_FALSE(cm->companion->outliers.empty()) << "with the posture experts' outlier model";
  model::ModelInfo without_hand = back->info();
  without_hand.classifier.hand_weight = 0.0;
  EXPECT_FALSE(
      model::ClassifierFromModel(
          model::MotionModel(without_hand, m->human_model().params(), m->grid(), m->classes()))
          ->companion);
  const EvalResult holdout = RunHoldout(*back, lib, SmallParams());
  EXPECT_GE(holdout.rows.back().recognition, 0.9);
}

TEST(CalibrateClassifier, RefusesMismatchedLibraries) {
  const motion::MotionLibrary lib = SmallLibrary(4);
  model::TrainingParams tp;
  tp.gmm.components = 4;
  tp.threads = 2;
  tp.classifier.calibrate = false;
  const std::shared_ptr<const model::MotionModel> m = model::TrainMotionModel(lib, tp);
  motion::MotionLibrary fewer = lib;
  fewer.classes.pop_back();
  EXPECT_THROW((void)model::CalibrateClassifier(*m, fewer, 2), std::invalid_argument);
  motion::MotionLibrary single = lib;
  single.classes[1].trajectories.resize(1);
  EXPECT_THROW((void)model::CalibrateClassifier(*m, single, 2), std::invalid_argument);
  EXPECT_THROW((void)model::CalibrateClassifier(*m, lib, 0), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::eval
