#include "core/planning/normal_sampler.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace foresight::planning {
namespace {

TEST(NormalSamplerTest, HasStandardNormalMomentsAndTails) {
  std::mt19937_64 rng(17);
  const NormalSampler normal;
  const int n = 2000000;
  double sum = 0.0, sum2 = 0.0, sum3 = 0.0, sum4 = 0.0;
  int beyond1 = 0, beyond2 = 0, beyond3 = 0, beyond_tail = 0;
  for (int i = 0; i < n; ++i) {
    const double x = normal(rng);
    sum += x;
    sum2 += x * x;
    sum3 += x * x * x;
    sum4 += x * x * x * x;
    const double a = std::abs(x);
    beyond1 += a > 1.0;
    beyond2 += a > 2.0;
    beyond3 += a > 3.0;
    beyond_tail += a > 3.442619855899;  // the ziggurat's tail region
  }
  EXPECT_NEAR(sum / n, 0.0, 0.003);
  EXPECT_NEAR(sum2 / n, 1.0, 0.004);
  EXPECT_NEAR(sum3 / n, 0.0, 0.01);
  EXPECT_NEAR(sum4 / n, 3.0, 0.03);
  // Two-sided normal tail probabilities 0.3173, 0.0455, 0.0027, 0.000576.
  EXPECT_NEAR(static_cast<double>(beyond1) / n, 0.31731, 0.0015);
  EXPECT_NEAR(static_cast<double>(beyond2) / n, 0.04550, 0.0005);
  EXPECT_NEAR(static_cast<double>(beyond3) / n, 0.00270, 0.0001);
  EXPECT_NEAR(static_cast<double>(beyond_tail) / n, 0.000576, 0.00005);
}

TEST(NormalSamplerTest, IsDeterministicForAnEngineState) {
  const NormalSampler normal;
  std::mt19937_64 a(5), b(5), c(6);
  std::vector<double> xa, xb, xc;
  for (int i = 0; i < 1000; ++i) {
    xa.push_back(normal(a));
    xb.push_back(normal(b));
    xc.push_back(normal(c));
  }
  EXPECT_EQ(xa, xb);
  EXPECT_NE(xa, xc);
}

}  // namespace
}  // namespace foresight::planning
