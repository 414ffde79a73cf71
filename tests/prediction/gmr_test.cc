// Tests of Gaussian mixture regression against conditionals known in closed form or computed by
// direct numeric integration.
#include "core/prediction/gmr.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/prediction/sampling.h"
#include "tests/testing/errors.h"

namespace foresight::prediction {
namespace {

using ::testing::HasSubstr;

using ::foresight::testing::InvalidArgumentMessage;

Gmm Bivariate(double mx, double my, double sx, double sy, double rho) {
  Eigen::Matrix2d s;
  s << sx * sx, rho * sx * sy, rho * sx * sy, sy * sy;
  return Gmm(Eigen::VectorXd::Ones(1), Eigen::Vector2d(mx, my), {s});
}

TEST(GmrTest, SingleBivariateGaussianIsExact) {
  const double mx = 1.0, my = -2.0, sx = 2.0, sy = 0.5, rho = -0.7;
  const Gmr gmr(Bivariate(mx, my, sx, sy, rho), {0});
  EXPECT_EQ(gmr.input_dims(), std::vector<int>{0});
  EXPECT_EQ(gmr.output_dims(), std::vector<int>{1});
  Eigen::RowVectorXd x(4);
  x << -3.0, 0.0, 1.0, 10.0;
  const GmrPrediction p = gmr.Predict(x);
  ASSERT_EQ(p.mean.rows(), 1);
  ASSERT_EQ(p.mean.cols(), 4);
  ASSERT_EQ(p.covariances.size(), 4u);
  for (int j = 0; j < 4; ++j) {
    EXPECT_NEAR(p.mean(0, j), my + rho * sy / sx * (x(j) - mx), 1e-12);
    EXPECT_NEAR(p.covariances[j](0, 0), sy * sy * (1 - rho * rho), 1e-12);
  }
  EXPECT_LT((gmr.PredictMean(x) - p.mean).norm(), 1e-14);
}

TEST(GmrTest, SingleGaussianWithSeveralInputsAndOutputsIsExact) {
  // 5-D Gaussian conditioned on dims {3, 1}: compare with the textbook Schur complement.
  std::mt19937_64 rng(3);
  const Eigen::MatrixXd s = testing::RandomSpd(5, 0.2, 3.0, &rng);
  Eigen::VectorXd mu(5);
  mu << 0.5, -1.0, 2.0, 0.0, 1.5;
  const Gmm g(Eigen::VectorXd::Ones(1), mu, {s});
  const std::vector<int> in = {3, 1};
  const std::vector<int> out = {0, 2, 4};
  const Gmr gmr(g, in);
  EXPECT_EQ(gmr.output_dims(), out);
  Eigen::MatrixXd s_ii(2, 2), s_oi(3, 2), s_oo(3, 3);
  for (int a = 0; a < 2; ++a) {
    for (int b = 0; b < 2; ++b) s_ii(a, b) = s(in[a], in[b]);
  }
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 2; ++b) s_oi(a, b) = s(out[a], in[b]);
    for (int b = 0; b < 3; ++b) s_oo(a, b) = s(out[a], out[b]);
  }
  const Eigen::MatrixXd gain = s_oi * s_ii.inverse();
  const Eigen::MatrixXd cond = s_oo - gain * s_oi.transpose();
  Eigen::MatrixXd queries(2, 3);
  queries << 0.3, -2.0, 5.0,  //
      -1.0, 0.5, 0.0;
  const GmrPrediction p = gmr.Predict(queries);
  for (int j = 0; j < 3; ++j) {
    const Eigen::Vector2d dx(queries(0, j) - mu(3), queries(1, j) - mu(1));
    const Eigen::Vector3d expected = Eigen::Vector3d(mu(0), mu(2), mu(4)) + gain * dx;
    EXPECT_LT((p.mean.col(j) - expected).norm(), 1e-12);
    EXPECT_LT((p.covariances[j] - cond).norm(), 1e-12);
  }
}

// p(y | x) of a 2-D mixture on a fine y grid: the conditional mean and variance by quadrature.
void NumericConditional(const Gmm& g, double x, double* mean, double* var) {
  const double lo = -30.0, hi = 30.0;
  const int steps = 60000;
  const double h = (hi - lo) / steps;
  double z = 0.0, m1 = 0.0, m2 = 0.0;
  for (int i = 0; i <= steps; ++i) {
    const double y = lo + i * h;
    const double p =
        (i == 0 || i == steps ? 0.5 : 1.0) * std::exp(g.LogDensity(Eigen::Vector2d(x, y)));
    z += p;
    m1 += p * y;
    m2 += p * y * y;
  }
  *mean = m1 / z;
  *var = m2 / z - *mean * *mean;
}

TEST(GmrTest, TwoComponentMixtureMatchesNumericConditional) {
  // Two overlapping, differently tilted components: the conditional is bimodal in places, and
  // the total covariance includes the between-component spread.
  Eigen::Matrix2d s0, s1;
  s0 << 1.0, 0.8, 0.8, 1.0;
  s1 << 0.5, -0.3, -0.3, 0.4;
  Eigen::Matrix2d mu;
  mu << -1.0, 1.5,  //
      0.0, 2.0;
  const Gmm g(Eigen::Vector2d(0.6, 0.4), mu, {s0, s1});
  const Gmr gmr(g, {0});
  Eigen::RowVectorXd x(5);
  x << -3.0, -0.5, 0.5, 1.5, 3.0;
  const GmrPrediction p = gmr.Predict(x);
  double max_between = 0.0;
  for (int j = 0; j < 5; ++j) {
    double mean = 0.0, var = 0.0;
    NumericConditional(g, x(j), &mean, &var);
    EXPECT_NEAR(p.mean(0, j), mean, 1e-8) << "x = " << x(j);
    EXPECT_NEAR(p.covariances[j](0, 0), var, 1e-7) << "x = " << x(j);
    // The 2009 formula sum h_i^2 Sigma_i^cond would be well below the true variance here.
    const Eigen::VectorXd h = gmr.Responsibilities(x.col(j));
    const double old = h(0) * h(0) * (1.0 - 0.64) + h(1) * h(1) * (0.4 - 0.09 / 0.5);
    max_between = std::max(max_between, var - old);
  }
  EXPECT_GT(max_between, 0.5);
}

TEST(GmrTest, ResponsibilitiesAreNormalisedAndFiniteFarAway) {
  Eigen::Matrix2d s;
  s << 1e-4, 0.0, 0.0, 1.0;
  Eigen::Matrix2d mu;
  mu << 0.0, 1.0,  //
      -1.0, 1.0;
  const Gmm g(Eigen::Vector2d(0.5, 0.5), mu, {s, s});
  const Gmr gmr(g, {0});
  Eigen::RowVectorXd x(3);
  x << 0.5, 1e3, -1e3;  // the last two: every linear-domain density is 0
  const Eigen::MatrixXd h = gmr.Responsibilities(x);
  ASSERT_TRUE(h.allFinite());
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(h.col(j).sum(), 1.0, 1e-15);
  EXPECT_NEAR(h(0, 0), 0.5, 1e-12);  // halfway: equal
  EXPECT_NEAR(h(1, 1), 1.0, 1e-12);  // far right: the right component
  EXPECT_NEAR(h(0, 2), 1.0, 1e-12);  // far left: the left one
  const GmrPrediction p = gmr.Predict(x);
  ASSERT_TRUE(p.mean.allFinite());
  EXPECT_NEAR(p.mean(0, 1), 1.0, 1e-9);
  EXPECT_NEAR(p.mean(0, 2), -1.0, 1e-9);
  // Halfway the total variance adds the spread between the two means: 1 + 1.
  EXPECT_NEAR(p.covariances[0](0, 0), 2.0, 1e-9);
}

TEST(GmrTest, CovariancesAreSymmetricPositiveDefinite) {
  std::mt19937_64 rng(9);
  Eigen::MatrixXd mu(4, 5);
  std::vector<Eigen::MatrixXd> s;
  for (int k = 0; k < 5; ++k) {
    for (int d = 0; d < 4; ++d) mu(d, k) = 3.0 * testing::Normal(&rng);
    s.push_back(testing::RandomSpd(4, 0.05, 1.0, &rng));
  }
  const Gmm g(Eigen::VectorXd::Constant(5, 0.2), mu, s);
  const GmrPrediction p = Regress(g, {0}, Eigen::RowVectorXd::LinSpaced(50, -6.0, 6.0));
  for (const Eigen::MatrixXd& c : p.covariances) {
    EXPECT_EQ(c, c.transpose());
    EXPECT_EQ(Eigen::LLT<Eigen::MatrixXd>(c).info(), Eigen::Success);
  }
}

TEST(GmrTest, RejectsBadDimensionsAndInputs) {
  const Gmm g = Bivariate(0, 0, 1, 1, 0.5);
  EXPECT_THAT(InvalidArgumentMessage([&] {
                Gmr gmr(g, {0, 1});
              }),
              HasSubstr("2 input dims leave no output of a 2-D model"));
  EXPECT_THAT(InvalidArgumentMessage([&] { Gmr gmr(g, {}); }), HasSubstr("no dimensions"));
  EXPECT_THAT(InvalidArgumentMessage([&] { Gmr gmr(g, {2}); }), HasSubstr("dimension 2 outside"));
  const Gmr gmr(g, {1});
  EXPECT_EQ(gmr.output_dims(), std::vector<int>{0});
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)gmr.Predict(Eigen::MatrixXd::Zero(2, 3)); }),
              HasSubstr("inputs have 2 rows, expected 1"));
  Eigen::RowVectorXd x(2);
  x << 0.0, NAN;
  EXPECT_THAT(InvalidArgumentMessage([&] { (void)gmr.Predict(x); }),
              HasSubstr("non-finite value nan at row 0, column 1"));
}

}  // namespace
}  // namespace foresight::prediction
