// Tests of the Gmm model class (validation, densities, marginals) and of DeduplicateColumns.
#include "core/prediction/gmm.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/prediction/sampling.h"
#include "tests/testing/errors.h"

namespace foresight::prediction {
namespace {

using ::testing::HasSubstr;

using ::foresight::testing::InvalidArgumentMessage;

// A 3-component mixture in 3-D with correlated covariances.
Gmm ThreeComponents() {
  std::mt19937_64 rng(7);
  Eigen::VectorXd w(3);
  w << 0.5, 0.3, 0.2;
  Eigen::MatrixXd mu(3, 3);
  mu << 0.0, 4.0, -3.0,  //
      1.0, -2.0, 2.0,    //
      0.5, 0.0, 3.0;
  std::vector<Eigen::MatrixXd> s;
  s.reserve(3);
  for (int k = 0; k < 3; ++k) s.push_back(testing::RandomSpd(3, 0.2, 2.0, &rng));
  return Gmm(w, mu, s);
}

// log p(x) the textbook way: inverse, determinant, linear-domain sum.
double NaiveLogDensity(const Gmm& g, const Eigen::VectorXd& x) {
  double p = 0.0;
  const int d = g.dim();
  for (int k = 0; k < g.components(); ++k) {
    const Eigen::MatrixXd& s = g.covariances()[k];
    const Eigen::VectorXd c = x - g.means().col(k);
    const double maha = c.dot(s.inverse() * c);
    p +=
        g.weights()(k) * std::exp(-0.5 * maha) / std::sqrt(std::pow(2 * M_PI, d) * s.determinant());
  }
  return std::log(p);
}

TEST(GmmTest, AccessorsReturnTheParameters) {
  const Gmm g = ThreeComponents();
  EXPECT_EQ(g.dim(), 3);
  EXPECT_EQ(g.components(), 3);
  EXPECT_NEAR(g.weights().sum(), 1.0, 1e-15);
  EXPECT_DOUBLE_EQ(g.means()(0, 1), 4.0);
  for (int k = 0; k < 3; ++k) {
    const Eigen::MatrixXd llt = g.cholesky(k) * g.cholesky(k).transpose();
    EXPECT_LT((llt - g.covariances()[k]).norm(), 1e-12);
    EXPECT_NEAR(g.log_normalizers()(k),
                -1.5 * std::log(2 * M_PI) - 0.5 * std::log(g.covariances()[k].determinant()),
                1e-12);
  }
}

TEST(GmmTest, SingleGaussianMatchesClosedForm) {
  // 2-D: sigma_x = 2, sigma_y = 0.5, rho = 0.6.
  Eigen::MatrixXd s(2, 2);
  s << 4.0, 0.6 * 2.0 * 0.5, 0.6 * 2.0 * 0.5, 0.25;
  const Gmm g(Eigen::VectorXd::Ones(1), Eigen::Vector2d(1.0, -1.0), {s});
  const Eigen::Vector2d x(2.5, -0.7);
  const double dx = (x(0) - 1.0) / 2.0;
  const double dy = (x(1) + 1.0) / 0.5;
  const double rho = 0.6;
  const double expected = -std::log(2 * M_PI * 2.0 * 0.5 * std::sqrt(1 - rho * rho)) -
                          (dx * dx - 2 * rho * dx * dy + dy * dy) / (2 * (1 - rho * rho));
  EXPECT_NEAR(g.LogDensity(x), expected, 1e-12);
}

TEST(GmmTest, MixtureDensityMatchesNaiveComputation) {
  const Gmm g = ThreeComponents();
  const testing::MixtureSample sample = testing::SampleMixture(g, 50, 3);
  const Eigen::VectorXd batch = g.LogDensities(sample.data);
  for (int i = 0; i < 50; ++i) {
    const Eigen::VectorXd x = sample.data.col(i);
    EXPECT_NEAR(g.LogDensity(x), NaiveLogDensity(g, x), 1e-10);
    EXPECT_NEAR(batch(i), g.LogDensity(x), 1e-12);
  }
}

TEST(GmmTest, ComponentLogDensitiesLogSumExpToTheDensity) {
  const Gmm g = ThreeComponents();
  const Eigen::MatrixXd x = testing::SampleMixture(g, 20, 4).data;
  const Eigen::MatrixXd lp = g.ComponentLogDensities(x);
  ASSERT_EQ(lp.rows(), 3);
  ASSERT_EQ(lp.cols(), 20);
  const Eigen::VectorXd l = g.LogDensities(x);
  for (int i = 0; i < 20; ++i) {
    EXPECT_NEAR(std::log(lp.col(i).array().exp().sum()), l(i), 1e-12);
  }
}

TEST(GmmTest, FarAwaySampleStaysFiniteInTheLogDomain) {
  // 1000 standard deviations away every component's linear density underflows to 0; the log
  // density must still be the (finite) log of the largest term.
  const Gmm g = ThreeComponents();
  const Eigen::Vector3d x(1000.0, -800.0, 900.0);
  const Eigen::MatrixXd lp = g.ComponentLogDensities(x);
  const double value = g.LogDensity(x);
  ASSERT_TRUE(std::isfinite(value));
  EXPECT_LT(value, -1e5);
  EXPECT_NEAR(value, lp.maxCoeff(), 1e-9 * std::abs(value));
  EXPECT_EQ(std::exp(NaiveLogDensity(g, x)), 0.0);  // what a linear-domain code would give
}

TEST(GmmTest, MarginalSelectsAndReordersDimensions) {
  const Gmm g = ThreeComponents();
  const Gmm m = g.Marginal({2, 0});
  ASSERT_EQ(m.dim(), 2);
  ASSERT_EQ(m.components(), 3);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(m.means()(0, k), g.means()(2, k));
    EXPECT_EQ(m.means()(1, k), g.means()(0, k));
    EXPECT_EQ(m.covariances()[k](0, 0), g.covariances()[k](2, 2));
    EXPECT_EQ(m.covariances()[k](0, 1), g.covariances()[k](2, 0));
    EXPECT_EQ(m.covariances()[k](1, 1), g.covariances()[k](0, 0));
  }
  EXPECT_EQ(m.weights(), g.weights());
  // The marginal density integrates the dropped dimension out: compare with a 1-D quadrature
  // of the joint over dim 1 at one point.
  const Eigen::Vector2d q(0.7, -0.4);  // (x2, x0)
  double integral = 0.0;
  const double lo = -40.0, hi = 40.0;
  const int steps = 40000;
  const double h = (hi - lo) / steps;
  for (int i = 0; i <= steps; ++i) {
    const Eigen::Vector3d x(q(1), lo + i * h, q(0));
    integral += (i == 0 || i == steps ? 0.5 : 1.0) * std::exp(g.LogDensity(x)) * h;
  }
  EXPECT_NEAR(m.LogDensity(q), std::log(integral), 1e-8);
}

TEST(GmmTest, MarginalRejectsBadDimensions) {
  const Gmm g = ThreeComponents();
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)g.Marginal({}); }), HasSubstr("no dimensions"));
  EXPECT_THAT(InvalidArgumentMessage([&] {
                (void)g.Marginal({0, 3});
              }),
              HasSubstr("dimension 3 outside [0, 3)"));
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)g.Marginal({-1}); }), HasSubstr("dimension -1"));
  EXPECT_THAT(InvalidArgumentMessage([&] {
                (void)g.Marginal({1, 1});
              }),
              HasSubstr("dimension 1 listed twice"));
}

TEST(GmmTest, DensityRejectsBadSamples) {
  const Gmm g = ThreeComponents();
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)g.LogDensity(Eigen::Vector2d(0, 0)); }),
              HasSubstr("sample has 2 entries, the model has dimension 3"));
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)g.LogDensity(Eigen::Vector3d(0, NAN, 0)); }),
              HasSubstr("non-finite value nan at row 1"));
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(3, 4);
  x(2, 3) = std::numeric_limits<double>::infinity();
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)g.LogDensities(x); }),
              HasSubstr("non-finite value inf at row 2, column 3"));
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)g.LogDensities(Eigen::MatrixXd::Zero(4, 2)); }),
              HasSubstr("samples have 4 rows, the model has dimension 3"));
}

// --- Constructor validation: a bundle loader rebuilds models through it, so garbage must be
// refused with a message, never accepted or crashed on.

struct Parts {
  Eigen::VectorXd w = Eigen::Vector2d(0.4, 0.6);
  Eigen::MatrixXd mu = Eigen::MatrixXd::Zero(2, 2);
  std::vector<Eigen::MatrixXd> s = {Eigen::MatrixXd::Identity(2, 2),
                                    Eigen::MatrixXd::Identity(2, 2)};
  std::string Build() const {
    return InvalidArgumentMessage([&] { Gmm g(w, mu, s); });
  }
};

TEST(GmmTest, ConstructorAcceptsValidParts) { EXPECT_EQ(Parts().Build(), "<no exception>"); }

TEST(GmmTest, ConstructorRejectsSizeMismatches) {
  Parts p;
  p.w = Eigen::VectorXd();
  EXPECT_THAT(p.Build(), HasSubstr("no components"));
  p = Parts();
  p.mu = Eigen::MatrixXd(0, 2);
  EXPECT_THAT(p.Build(), HasSubstr("dimension 0"));
  p = Parts();
  p.mu = Eigen::MatrixXd::Zero(2, 3);
  EXPECT_THAT(p.Build(), HasSubstr("means are 2 x 3 but there are 2 weights"));
  p = Parts();
  p.s.pop_back();
  EXPECT_THAT(p.Build(), HasSubstr("1 covariances for 2 components"));
  p = Parts();
  p.s[1] = Eigen::MatrixXd::Identity(3, 3);
  EXPECT_THAT(p.Build(), HasSubstr("covariance of component 1 is 3 x 3, expected 2 x 2"));
}

TEST(GmmTest, ConstructorRejectsBadWeights) {
  Parts p;
  p.w = Eigen::Vector2d(0.5, 0.6);
  EXPECT_THAT(p.Build(), HasSubstr("weights sum to 1.1"));
  p.w = Eigen::Vector2d(1.5, -0.5);
  EXPECT_THAT(p.Build(), HasSubstr("weight of component 1 is negative (-0.5)"));
  p.w = Eigen::Vector2d(NAN, 0.5);
  EXPECT_THAT(p.Build(), HasSubstr("Gmm weights: non-finite value nan"));
  p.w = Eigen::Vector2d(0.4, 0.6 + 5e-7);  // within 1e-6: accepted and renormalised
  EXPECT_EQ(p.Build(), "<no exception>");
  Gmm g(p.w, p.mu, p.s);
  EXPECT_NEAR(g.weights().sum(), 1.0, 1e-15);
}

TEST(GmmTest, ConstructorRejectsBadMeansAndCovariances) {
  Parts p;
  p.mu(1, 1) = std::numeric_limits<double>::infinity();
  EXPECT_THAT(p.Build(), HasSubstr("Gmm means: non-finite value inf at row 1, column 1"));
  p = Parts();
  p.s[0](0, 1) = NAN;
  EXPECT_THAT(p.Build(), HasSubstr("covariance of component 0: non-finite value nan"));
  p = Parts();
  p.s[1](0, 1) = 0.3;  // (1,0) stays 0
  EXPECT_THAT(p.Build(),
              HasSubstr("covariance of component 1 is not symmetric: (1,0) = 0 but (0,1) = 0.3"));
  p = Parts();
  p.s[0] << 1.0, 2.0, 2.0, 1.0;  // eigenvalues 3 and -1
  EXPECT_THAT(p.Build(), HasSubstr("covariance of component 0 is not positive definite"));
  p = Parts();
  p.s[1] = Eigen::MatrixXd::Zero(2, 2);
  EXPECT_THAT(p.Build(), HasSubstr("covariance of component 1 is not positive definite"));
}

TEST(GmmTest, ConstructorSymmetrisesWithinRoundingTolerance) {
  Parts p;
  p.s[0](0, 1) = 0.5;
  p.s[0](1, 0) = 0.5 + 1e-12;
  const Gmm g(p.w, p.mu, p.s);
  EXPECT_EQ(g.covariances()[0](0, 1), g.covariances()[0](1, 0));
}

// --- DeduplicateColumns

TEST(DeduplicateColumnsTest, CollapsesEqualColumnsInOrderOfFirstOccurrence) {
  Eigen::MatrixXd x(2, 7);
  x << 1, 2, 1, 3, 2, 1, 0.0,  //
      5, 6, 5, 7, 6, 5, -0.0;
  x(1, 6) = -0.0;
  Eigen::MatrixXd y = x;
  y(1, 6) = 0.0;
  Eigen::MatrixXd both(2, 8);
  both << x, y.col(6);
  const UniqueColumns u = DeduplicateColumns(both);
  ASSERT_EQ(u.data.cols(), 4);
  EXPECT_EQ(u.data.col(0), Eigen::Vector2d(1, 5));
  EXPECT_EQ(u.data.col(1), Eigen::Vector2d(2, 6));
  EXPECT_EQ(u.data.col(2), Eigen::Vector2d(3, 7));
  EXPECT_EQ(u.data.col(3), Eigen::Vector2d(0, 0));  // -0.0 and +0.0 are one value
  EXPECT_EQ(u.counts, Eigen::Vector4d(3, 2, 1, 2));
  EXPECT_EQ(u.index, (std::vector<int>{0, 1, 0, 2, 1, 0, 3, 3}));
}

TEST(DeduplicateColumnsTest, KeepsNearlyEqualColumnsApart) {
  Eigen::MatrixXd x(1, 2);
  x << 1.0, std::nextafter(1.0, 2.0);
  EXPECT_EQ(DeduplicateColumns(x).data.cols(), 2);
}

TEST(DeduplicateColumnsTest, RejectsNonFiniteData) {
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(3, 3);
  x(0, 2) = NAN;
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)DeduplicateColumns(x); }),
              HasSubstr("non-finite value nan at row 0, column 2"));
}

}  // namespace
}  // namespace foresight::prediction
