// Tests of FitGmm / RefineGmm: EM properties, recovery of a known mixture, degenerate data,
// weights, determinism, bad input, and a smoke run on the authors' recordings.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "core/motion/library.h"
#include "core/prediction/gmm.h"
#include "core/prediction/gmr.h"
#include "tests/prediction/sampling.h"
#include "tests/testing/errors.h"
#include "tests/testing/temp_dir.h"

namespace foresight::prediction {
namespace {

using ::testing::HasSubstr;

using ::foresight::testing::InvalidArgumentMessage;

// Three well-separated Gaussians in D dims (D >= 2) with distinct shapes and weights.
Gmm SeparatedMixture(int d) {
  std::mt19937_64 rng(11 + d);
  Eigen::VectorXd w(3);
  w << 0.5, 0.3, 0.2;
  Eigen::MatrixXd mu = Eigen::MatrixXd::Zero(d, 3);
  mu(0, 1) = 12.0;
  mu(1, 2) = 12.0;
  mu(0, 2) = 6.0;
  std::vector<Eigen::MatrixXd> s;
  s.push_back(testing::RandomSpd(d, 0.5, 2.0, &rng));
  s.push_back(testing::RandomSpd(d, 0.2, 1.0, &rng));
  s.push_back(testing::RandomSpd(d, 0.1, 3.0, &rng));
  return Gmm(w, mu, s);
}

// Index of the fitted component whose mean is nearest to `mean`.
int Nearest(const Gmm& g, const Eigen::VectorXd& mean) {
  int best = 0;
  (g.means().colwise() - mean).colwise().squaredNorm().minCoeff(&best);
  return best;
}

// Every covariance finite and positive definite with eigenvalues >= the floor.
void ExpectHealthy(const Gmm& g, double floor) {
  ASSERT_TRUE(g.weights().allFinite());
  ASSERT_TRUE(g.means().allFinite());
  for (int k = 0; k < g.components(); ++k) {
    ASSERT_TRUE(g.covariances()[k].allFinite()) << "component " << k;
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(g.covariances()[k]);
    EXPECT_GE(es.eigenvalues().minCoeff(), 0.99 * floor) << "component " << k;
  }
}

void ExpectSameFit(const GmmFitResult& a, const GmmFitResult& b, double tol) {
  ASSERT_EQ(a.iterations, b.iterations);
  ASSERT_EQ(a.history.size(), b.history.size());
  for (size_t i = 0; i < a.history.size(); ++i) EXPECT_NEAR(a.history[i], b.history[i], tol);
  EXPECT_LE((a.gmm.weights() - b.gmm.weights()).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((a.gmm.means() - b.gmm.means()).cwiseAbs().maxCoeff(), tol);
  for (int k = 0; k < a.gmm.components(); ++k) {
    EXPECT_LE((a.gmm.covariances()[k] - b.gmm.covariances()[k]).cwiseAbs().maxCoeff(), tol);
  }
}

TEST(FitGmmTest, LogLikelihoodNeverDecreases) {
  // Overlapping components make EM take many small steps. Exact EM (no responsibility cutoff)
  // and a floor far below the data variance: every step must raise the likelihood.
  std::mt19937_64 rng(5);
  Eigen::MatrixXd mu(4, 4);
  mu << 0, 1, 2, 0.5,  //
      0, 1, -1, 2,     //
      0, 0, 1, 1,      //
      1, 0, 0, 1;
  std::vector<Eigen::MatrixXd> s;
  s.reserve(4);
  for (int k = 0; k < 4; ++k) s.push_back(testing::RandomSpd(4, 0.3, 1.5, &rng));
  const Gmm truth(Eigen::Vector4d(0.25, 0.25, 0.25, 0.25), mu, s);
  const Eigen::MatrixXd x = testing::SampleMixture(truth, 2000, 6).data;
  GmmFitParams p;
  p.components = 6;
  p.max_iterations = 150;
  p.tolerance = 0.0;
  p.min_iterations = 150;
  p.covariance_floor = 1e-10;
  p.responsibility_cutoff = 0.0;
  const GmmFitResult r = FitGmm(x, p);
  ASSERT_EQ(r.reseeded_components, 0);
  ASSERT_EQ(r.iterations, 150);
  ASSERT_EQ(r.history.size(), 151u);
  EXPECT_EQ(r.status, GmmFitStatus::kIterationCap);
  for (size_t i = 1; i < r.history.size(); ++i) {
    EXPECT_GE(r.history[i], r.history[i - 1] - 1e-12) << "iteration " << i;
  }
  EXPECT_GT(r.history.back(), r.history.front() + 0.01);  // it did climb
  // The reported likelihood is the returned model's.
  EXPECT_NEAR(r.mean_log_likelihood, r.gmm.LogDensities(x).mean(), 1e-10);
  EXPECT_EQ(r.mean_log_likelihood, r.history.back());
}

TEST(FitGmmTest, PrunedEStepMatchesExactEm) {
  // The default responsibility cutoff prunes components from the E-step; the fit must be the
  // exact EM's up to rounding.
  const Gmm truth = SeparatedMixture(4);
  const Eigen::MatrixXd x = testing::SampleMixture(truth, 1500, 8).data;
  GmmFitParams p;
  p.components = 5;
  p.max_iterations = 40;
  p.min_iterations = 40;
  const GmmFitResult pruned = FitGmm(x, p);
  p.responsibility_cutoff = 0.0;
  const GmmFitResult exact = FitGmm(x, p);
  ExpectSameFit(pruned, exact, 1e-8);
}

TEST(FitGmmTest, RecoversThreeSeparatedGaussians2D) {
  const Gmm truth = SeparatedMixture(2);
  const Eigen::MatrixXd x = testing::SampleMixture(truth, 6000, 1).data;
  GmmFitParams p;
  p.components = 3;
  p.covariance_floor = 1e-6;
  const GmmFitResult r = FitGmm(x, p);
  EXPECT_EQ(r.status, GmmFitStatus::kConverged);
  std::vector<int> matched;
  for (int k = 0; k < 3; ++k) {
    const int j = Nearest(r.gmm, truth.means().col(k));
    matched.push_back(j);
    EXPECT_NEAR(r.gmm.weights()(j), truth.weights()(k), 0.02) << "component " << k;
    EXPECT_LT((r.gmm.means().col(j) - truth.means().col(k)).norm(), 0.1) << "component " << k;
    const Eigen::MatrixXd& s = truth.covariances()[k];
    EXPECT_LT((r.gmm.covariances()[j] - s).norm() / s.norm(), 0.1) << "component " << k;
  }
  std::sort(matched.begin(), matched.end());
  EXPECT_EQ(matched, (std::vector<int>{0, 1, 2}));  // one fitted component per true one
  // The fit explains the data at least as well as the truth does (it is the ML estimate).
  EXPECT_GE(r.mean_log_likelihood, truth.LogDensities(x).mean());
}

TEST(FitGmmTest, RecoversThreeSeparatedGaussians4D) {
  const Gmm truth = SeparatedMixture(4);
  const Eigen::MatrixXd x = testing::SampleMixture(truth, 8000, 2).data;
  GmmFitParams p;
  p.components = 3;
  p.seed = 3;
  const GmmFitResult r = FitGmm(x, p);
  std::vector<int> matched;
  for (int k = 0; k < 3; ++k) {
    const int j = Nearest(r.gmm, truth.means().col(k));
    matched.push_back(j);
    EXPECT_NEAR(r.gmm.weights()(j), truth.weights()(k), 0.02) << "component " << k;
    EXPECT_LT((r.gmm.means().col(j) - truth.means().col(k)).norm(), 0.15) << "component " << k;
    const Eigen::MatrixXd& s = truth.covariances()[k];
    EXPECT_LT((r.gmm.covariances()[j] - s).norm() / s.norm(), 0.12) << "component " << k;
  }
  std::sort(matched.begin(), matched.end());
  EXPECT_EQ(matched, (std::vector<int>{0, 1, 2}));
}

// Data like the recordings: few distinct postures, each held for many consecutive samples.
Eigen::MatrixXd HeavilyRepeated(int distinct, int d, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<Eigen::VectorXd> cols;
  Eigen::VectorXd walk = Eigen::VectorXd::Zero(d);
  for (int i = 0; i < distinct; ++i) {
    for (int j = 0; j < d; ++j) walk(j) += 0.05 * testing::Normal(&rng);
    const int copies = 1 + static_cast<int>(testing::Uniform(&rng) * 12);
    for (int c = 0; c < copies; ++c) cols.push_back(walk);
  }
  Eigen::MatrixXd x(d, cols.size());
  for (size_t i = 0; i < cols.size(); ++i) x.col(i) = cols[i];
  return x;
}

TEST(FitGmmTest, HeavilyRepeatedColumnsGiveAFiniteModel) {
  // ~85% of the columns repeat the previous one; K = 20 components on 60 distinct points in
  // 12-D means many components sit on a handful of points: only the floor keeps them PD.
  const Eigen::MatrixXd x = HeavilyRepeated(60, 12, 9);
  ASSERT_GT(x.cols(), 300);
  for (const bool dedup : {true, false}) {
    GmmFitParams p;
    p.deduplicate = dedup;
    const GmmFitResult r = FitGmm(x, p);
    SCOPED_TRACE(dedup ? "deduplicated" : "raw");
    ExpectHealthy(r.gmm, p.covariance_floor);
    EXPECT_TRUE(std::isfinite(r.mean_log_likelihood));
    EXPECT_TRUE(r.gmm.LogDensities(x).allFinite());
    for (double v : r.history) EXPECT_TRUE(std::isfinite(v));
  }
}

TEST(FitGmmTest, AllIdenticalSamplesFitWithoutNan) {
  // The extreme case: every column the same. One component, covariance = the floor.
  const Eigen::MatrixXd x = Eigen::MatrixXd::Constant(3, 50, 0.25);
  GmmFitParams p;
  p.components = 1;
  const GmmFitResult r = FitGmm(x, p);
  ExpectHealthy(r.gmm, p.covariance_floor);
  EXPECT_LT((r.gmm.covariances()[0] - p.covariance_floor * Eigen::MatrixXd::Identity(3, 3)).norm(),
            1e-15);
  EXPECT_NEAR(r.mean_log_likelihood, -1.5 * std::log(2 * M_PI * p.covariance_floor), 1e-9);
  // Without deduplication K may exceed the distinct count (all weight on equal points).
  p.components = 3;
  p.deduplicate = false;
  const GmmFitResult r3 = FitGmm(x, p);
  ExpectHealthy(r3.gmm, p.covariance_floor);
  EXPECT_TRUE(std::isfinite(r3.mean_log_likelihood));
  // With it, more components than distinct samples is refused.
  p.deduplicate = true;
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(x, p); }),
              HasSubstr("K = 3 components but only 1 distinct samples"));
}

TEST(FitGmmTest, SamplesBeyondDoublePrecisionAreRefusedNotAnInternalError) {
  // One value of 1e200 squares to infinity: every component collapses at once. That is bad data
  // (std::invalid_argument), where it once failed an internal invariant.
  Eigen::MatrixXd x = testing::SampleMixture(SeparatedMixture(3), 200, 5).data;
  x(1, 17) = 1e200;
  GmmFitParams p;
  p.components = 3;
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(x, p); }), HasSubstr("collapsed"));
}

// Distinct columns with integer counts, and the same data with the copies written out.
struct WeightedAndDuplicated {
  Eigen::MatrixXd unique;
  Eigen::VectorXd counts;
  Eigen::MatrixXd consecutive;  // copies next to each other
  Eigen::MatrixXd shuffled;     // copies spread out
};

WeightedAndDuplicated MakeWeighted(std::uint64_t seed) {
  const Gmm truth = SeparatedMixture(3);
  WeightedAndDuplicated out;
  out.unique = testing::SampleMixture(truth, 400, seed).data;
  std::mt19937_64 rng(seed + 1);
  out.counts.resize(400);
  std::vector<int> expanded;
  for (int i = 0; i < 400; ++i) {
    out.counts(i) = 1 + static_cast<int>(testing::Uniform(&rng) * 4);
    for (int c = 0; c < out.counts(i); ++c) expanded.push_back(i);
  }
  out.consecutive.resize(3, expanded.size());
  for (size_t j = 0; j < expanded.size(); ++j) out.consecutive.col(j) = out.unique.col(expanded[j]);
  // Shuffle, keeping first occurrences in order (a column's first copy before the next's).
  std::vector<int> order(expanded.size());
  std::iota(order.begin(), order.end(), 0);
  for (size_t j = order.size() - 1; j > 0; --j) {
    std::swap(order[j], order[static_cast<size_t>(testing::Uniform(&rng) * (j + 1))]);
  }
  out.shuffled.resize(3, expanded.size());
  for (size_t j = 0; j < order.size(); ++j) out.shuffled.col(j) = out.consecutive.col(order[j]);
  return out;
}

TEST(FitGmmTest, WeightedFitEqualsDuplicatedFit) {
  const WeightedAndDuplicated d = MakeWeighted(21);
  GmmFitParams p;
  p.components = 4;
  // With deduplication (the default) duplicated data become exactly the weighted problem.
  const GmmFitResult weighted = FitGmm(d.unique, d.counts, p);
  const GmmFitResult duplicated = FitGmm(d.consecutive, p);
  ExpectSameFit(weighted, duplicated, 0.0);
  // Without it, EM on the copies runs a different computation with the same mathematics.
  p.deduplicate = false;
  const GmmFitResult weighted_raw = FitGmm(d.unique, d.counts, p);
  const GmmFitResult duplicated_raw = FitGmm(d.consecutive, p);
  ExpectSameFit(weighted_raw, duplicated_raw, 1e-9);
  // Copies spread through the data (k-means++ would draw other points): same EM from the same
  // initial model.
  p.max_iterations = 30;
  const GmmFitResult from_weighted = RefineGmm(weighted.gmm, d.unique, d.counts, p);
  const GmmFitResult from_shuffled =
      RefineGmm(weighted.gmm, d.shuffled, Eigen::VectorXd::Ones(d.shuffled.cols()), p);
  ExpectSameFit(from_weighted, from_shuffled, 1e-9);
  // And the weights are not ignored: unit weights on the unique columns give another fit.
  const GmmFitResult unweighted = RefineGmm(weighted.gmm, d.unique, Eigen::VectorXd::Ones(400), p);
  EXPECT_GT(std::abs(unweighted.mean_log_likelihood - from_weighted.mean_log_likelihood), 1e-6);
}

TEST(FitGmmTest, ZeroWeightSamplesAreIgnored) {
  const WeightedAndDuplicated d = MakeWeighted(4);
  Eigen::MatrixXd with_outliers(3, d.unique.cols() + 2);
  with_outliers << d.unique, Eigen::MatrixXd::Constant(3, 2, 1e3);
  Eigen::VectorXd w(d.unique.cols() + 2);
  w << d.counts, 0.0, 0.0;
  GmmFitParams p;
  p.components = 4;
  ExpectSameFit(FitGmm(with_outliers, w, p), FitGmm(d.unique, d.counts, p), 0.0);
  p.deduplicate = false;
  ExpectSameFit(FitGmm(with_outliers, w, p), FitGmm(d.unique, d.counts, p), 0.0);
}

TEST(FitGmmTest, SameSeedSameFitOtherSeedOtherStart) {
  const Eigen::MatrixXd x = testing::SampleMixture(SeparatedMixture(4), 1000, 12).data;
  GmmFitParams p;
  p.components = 8;
  p.seed = 42;
  const GmmFitResult a = FitGmm(x, p);
  const GmmFitResult b = FitGmm(x, p);
  ExpectSameFit(a, b, 0.0);
  p.seed = 43;
  const GmmFitResult c = FitGmm(x, p);
  EXPECT_NE(a.history.front(), c.history.front());
}

TEST(FitGmmTest, RestartsKeepTheMostLikelyOfSuccessiveSeedings) {
  // Three clusters fitted with eight components: how the surplus components split the clusters
  // depends on the seeding, and so does the local optimum EM ends in.
  const Eigen::MatrixXd x = testing::SampleMixture(SeparatedMixture(4), 1000, 12).data;
  int improved = 0;
  for (std::uint64_t seed = 1; seed <= 12; ++seed) {
    GmmFitParams p;
    p.components = 8;
    p.seed = seed;
    const GmmFitResult once = FitGmm(x, p);
    p.restarts = 4;
    const GmmFitResult best = FitGmm(x, p);
    // The first seeding is the single fit's, so the best of four is never worse.
    EXPECT_GE(best.mean_log_likelihood, once.mean_log_likelihood) << "seed " << seed;
    ExpectSameFit(FitGmm(x, p), best, 0.0);
    if (best.mean_log_likelihood > once.mean_log_likelihood + 1e-6) ++improved;
  }
  EXPECT_GT(improved, 0) << "no seed's single fit was a local optimum; the data test nothing";
}

TEST(FitGmmTest, ConcurrentFitsMatchSequentialOnes) {
  // FitGmm keeps no shared state: fits on two threads equal the same fits run one by one.
  std::vector<Eigen::MatrixXd> data;
  data.reserve(4);
  for (int i = 0; i < 4; ++i)
    data.push_back(testing::SampleMixture(SeparatedMixture(3), 800, 30 + i).data);
  GmmFitParams p;
  p.components = 6;
  std::vector<GmmFitResult> sequential;
  sequential.reserve(data.size());
  for (const Eigen::MatrixXd& x : data) sequential.push_back(FitGmm(x, p));
  std::vector<std::vector<double>> parallel(4);
  std::vector<std::thread> threads;
  threads.reserve(2);
  for (int t = 0; t < 2; ++t) {
    threads.emplace_back([&, t] {
      for (int i = t; i < 4; i += 2) parallel[i] = FitGmm(data[i], p).history;
    });
  }
  for (std::thread& t : threads) t.join();
  for (int i = 0; i < 4; ++i) EXPECT_EQ(parallel[i], sequential[i].history) << "data set " << i;
}

TEST(FitGmmTest, StopsOnTheGainToleranceOrTheCap) {
  const Eigen::MatrixXd x = testing::SampleMixture(SeparatedMixture(2), 1500, 13).data;
  GmmFitParams p;
  p.components = 3;
  p.tolerance = 1e-3;
  const GmmFitResult converged = FitGmm(x, p);
  EXPECT_EQ(converged.status, GmmFitStatus::kConverged);
  EXPECT_LT(converged.iterations, p.max_iterations);
  EXPECT_GE(converged.iterations, p.min_iterations);
  const size_t n = converged.history.size();
  EXPECT_EQ(n, static_cast<size_t>(converged.iterations) + 1);
  EXPECT_LT(converged.history[n - 1] - converged.history[n - 2], p.tolerance);
  p.max_iterations = 2;
  p.min_iterations = 0;
  p.tolerance = 0.0;
  const GmmFitResult capped = FitGmm(x, p);
  EXPECT_EQ(capped.status, GmmFitStatus::kIterationCap);
  EXPECT_EQ(capped.iterations, 2);
  EXPECT_EQ(capped.history.size(), 3u);
}

TEST(FitGmmTest, RefineStartsFromTheGivenModel) {
  const Eigen::MatrixXd x = testing::SampleMixture(SeparatedMixture(3), 1200, 14).data;
  GmmFitParams p;
  p.components = 3;
  const GmmFitResult first = FitGmm(x, p);
  const GmmFitResult again = RefineGmm(first.gmm, x, Eigen::VectorXd::Ones(x.cols()), p);
  EXPECT_NEAR(again.history.front(), first.mean_log_likelihood, 1e-12);
  EXPECT_GE(again.mean_log_likelihood, first.mean_log_likelihood - 1e-6);
}

TEST(FitGmmTest, CollapsedComponentIsReseeded) {
  // Start with one component a thousand units away from every sample: it gets no
  // responsibility, so it collapses and must be reseeded instead of becoming NaN.
  const Gmm truth = SeparatedMixture(2);
  const Eigen::MatrixXd x = testing::SampleMixture(truth, 1000, 15).data;
  Eigen::MatrixXd mu(2, 4);
  mu << truth.means(), Eigen::Vector2d(1e3, -1e3);
  std::vector<Eigen::MatrixXd> s = truth.covariances();
  s.push_back(Eigen::MatrixXd::Identity(2, 2));
  const Gmm start(Eigen::Vector4d(0.3, 0.3, 0.3, 0.1), mu, s);
  GmmFitParams p;
  const GmmFitResult r = RefineGmm(start, x, Eigen::VectorXd::Ones(x.cols()), p);
  EXPECT_GE(r.reseeded_components, 1);
  ExpectHealthy(r.gmm, p.covariance_floor);
  EXPECT_TRUE(std::isfinite(r.mean_log_likelihood));
  EXPECT_LT(r.gmm.means().cwiseAbs().maxCoeff(), 100.0);  // nobody left out there
  EXPECT_GT(r.gmm.weights().minCoeff(), p.min_component_weight);
  // With reseeding disabled the component stays, finite, with a negligible weight.
  p.max_reseeds = 0;
  const GmmFitResult kept = RefineGmm(start, x, Eigen::VectorXd::Ones(x.cols()), p);
  EXPECT_EQ(kept.reseeded_components, 0);
  ExpectHealthy(kept.gmm, p.covariance_floor);
  EXPECT_LT(kept.gmm.weights().minCoeff(), 1e-10);
}

TEST(FitGmmTest, RejectsBadInputNamingTheValues) {
  Eigen::MatrixXd x = testing::SampleMixture(SeparatedMixture(2), 10, 16).data;
  GmmFitParams p;
  p.components = 3;
  Eigen::MatrixXd bad = x;
  bad(1, 4) = NAN;
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(bad, p); }),
              HasSubstr("FitGmm data: non-finite value nan at row 1, column 4"));
  p.components = 11;
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(x, p); }),
              HasSubstr("K = 11 components but only 10 samples"));
  p.components = 3;
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(Eigen::MatrixXd(0, 10), p); }),
              HasSubstr("dimension D = 0"));
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(Eigen::MatrixXd(2, 0), p); }),
              HasSubstr("no samples"));
  Eigen::VectorXd w = Eigen::VectorXd::Ones(10);
  w(7) = -0.5;
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(x, w, p); }), HasSubstr("weight 7 = -0.5"));
  w(7) = std::numeric_limits<double>::infinity();
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(x, w, p); }), HasSubstr("weight 7 = inf"));
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(x, Eigen::VectorXd::Ones(9), p); }),
              HasSubstr("9 weights for 10 samples"));
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(x, Eigen::VectorXd::Zero(10), p); }),
              HasSubstr("every weight is 0"));
  w = Eigen::VectorXd::Zero(10);
  w.head(2).setOnes();
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)FitGmm(x, w, p); }),
              HasSubstr("K = 3 components but only 2 samples with a positive weight"));
  const Gmm g3 = SeparatedMixture(3);
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)RefineGmm(g3, x, Eigen::VectorXd::Ones(10), p); }),
              HasSubstr("initial model has dimension 3, data have 2 rows"));
}

TEST(FitGmmTest, RejectsBadParams) {
  const Eigen::MatrixXd x = testing::SampleMixture(SeparatedMixture(2), 50, 17).data;
  auto message = [&](auto edit) {
    GmmFitParams p;
    p.components = 2;
    edit(&p);
    return InvalidArgumentMessage([&] { (void)FitGmm(x, p); });
  };
  EXPECT_THAT(message([](GmmFitParams* p) { p->components = 0; }),
              HasSubstr("GmmFitParams.components = 0"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->max_iterations = 0; }),
              HasSubstr("GmmFitParams.max_iterations = 0"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->min_iterations = 500; }),
              HasSubstr("GmmFitParams.min_iterations = 500"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->tolerance = -1; }),
              HasSubstr("GmmFitParams.tolerance = -1"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->covariance_floor = 0; }),
              HasSubstr("GmmFitParams.covariance_floor = 0 must be finite and > 0"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->covariance_floor = NAN; }),
              HasSubstr("GmmFitParams.covariance_floor = nan"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->kmeans_iterations = -2; }),
              HasSubstr("GmmFitParams.kmeans_iterations = -2"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->min_component_weight = 0.5; }),
              HasSubstr("GmmFitParams.min_component_weight = 0.5 must be in [0, 1/K) for K = 2"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->max_reseeds = -1; }),
              HasSubstr("GmmFitParams.max_reseeds = -1"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->restarts = 0; }),
              HasSubstr("GmmFitParams.restarts = 0 must be >= 1"));
  EXPECT_THAT(message([](GmmFitParams* p) { p->responsibility_cutoff = 0.1; }),
              HasSubstr("GmmFitParams.responsibility_cutoff = 0.1"));
}

// --- The authors' recordings (skipped when ../shared/data is absent).

// Columns [a * sample index; q] of every trajectory of one class.
Eigen::MatrixXd TimeAndPosture(const motion::MotionClass& c, double a) {
  int n = 0;
  for (const motion::Trajectory& t : c.trajectories) n += t.size();
  Eigen::MatrixXd x(1 + motion::kHumanDof, n);
  int j = 0;
  for (const motion::Trajectory& t : c.trajectories) {
    for (int i = 0; i < t.size(); ++i, ++j) {
      x(0, j) = a * t.time(i);
      x.block(1, j, motion::kHumanDof, 1) = t.q.col(i);
    }
  }
  return x;
}

TEST(FitGmmRealDataTest, Iros8ClassFitsAndRegresses) {
  const std::string dir = foresight::testing::DataDir("iros8");
  if (dir.empty()) GTEST_SKIP() << "no recordings at " << FORESIGHT_DATA_DIR << "/iros8";
  const motion::MotionLibrary lib = motion::LoadLibrary(dir);
  ASSERT_EQ(lib.classes.size(), 8u);
  const double a = 0.01;  // time scale for k-means
  const Eigen::MatrixXd x = TimeAndPosture(lib.classes[0], a);
  ASSERT_EQ(x.cols(), 2500);
  GmmFitParams p;  // the authors' K = 20 and floor 1e-5
  const GmmFitResult r = FitGmm(x, p);
  ExpectHealthy(r.gmm, p.covariance_floor);
  EXPECT_EQ(r.status, GmmFitStatus::kConverged);
  EXPECT_EQ(r.reseeded_components, 0);
  // A floored EM may dip by O(floor) per sample near its fixed point, never more.
  for (size_t i = 1; i < r.history.size(); ++i) {
    EXPECT_GE(r.history[i], r.history[i - 1] - 1e-3) << "iteration " << i;
  }
  EXPECT_NEAR(r.mean_log_likelihood, r.gmm.LogDensities(x).mean(), 1e-9);
  // GMR over time gives a finite mean motion with PD covariances.
  const Gmr gmr(r.gmm, {0});
  const Eigen::RowVectorXd t = Eigen::RowVectorXd::LinSpaced(100, 0.0, 99.0 * a);
  const GmrPrediction pred = gmr.Predict(t);
  ASSERT_EQ(pred.mean.rows(), motion::kHumanDof);
  ASSERT_EQ(pred.mean.cols(), 100);
  EXPECT_TRUE(pred.mean.allFinite());
  for (const Eigen::MatrixXd& c : pred.covariances) {
    EXPECT_EQ(Eigen::LLT<Eigen::MatrixXd>(c).info(), Eigen::Success);
  }
}

TEST(FitGmmRealDataTest, Iros8PosturesOnlyAreHeavilyRepeated) {
  // Without time, ~60% of the postures repeat the previous one exactly.
  const std::string dir = foresight::testing::DataDir("iros8");
  if (dir.empty()) GTEST_SKIP() << "no recordings at " << FORESIGHT_DATA_DIR << "/iros8";
  const motion::MotionLibrary lib = motion::LoadLibrary(dir);
  const Eigen::MatrixXd q = TimeAndPosture(lib.classes[3], 1.0).bottomRows(motion::kHumanDof);
  const UniqueColumns u = DeduplicateColumns(q);
  EXPECT_LT(u.data.cols(), q.cols() / 2);
  for (const bool dedup : {true, false}) {
    GmmFitParams p;
    p.deduplicate = dedup;
    const GmmFitResult r = FitGmm(q, p);
    SCOPED_TRACE(dedup ? "deduplicated" : "raw");
    ExpectHealthy(r.gmm, p.covariance_floor);
    EXPECT_TRUE(r.gmm.LogDensities(q).allFinite());
  }
}

}  // namespace
}  // namespace foresight::prediction
