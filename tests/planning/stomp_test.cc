// EIGEN_RUNTIME_NO_MALLOC must come before any Eigen header of this translation unit.
#define EIGEN_RUNTIME_NO_MALLOC
#include "core/planning/stomp.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "core/planning/robot_stomp_cost.h"
#include "core/planning/scene.h"
#include "tests/testing/malloc_counter.h"

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

// A point in the plane among discs: the classic 2-D STOMP test problem.
class DiscCost final : public StompCost {
 public:
  struct Disc {
    double x, y, r;
  };
  std::vector<Disc> discs;
  double margin = 0.05;
  double weight = 100.0;
  double smoothness = 1e-4;
  // Optional pull towards large y (to push against the joint limits).
  double lift = 0.0;
  Eigen::Vector2d lower = Eigen::Vector2d::Constant(-0.5);
  Eigen::Vector2d upper = Eigen::Vector2d::Constant(1.5);
  double worst_limit_violation = 0.0;  // over every trajectory STOMP evaluated
  long evaluations = 0;
  std::atomic<bool>* cancel = nullptr;
  long cancel_at = -1;  // raise *cancel during this evaluation (1-based)
  // Move expire->deadline to "now" during evaluation expire_at: from then on it has passed.
  Termination* expire = nullptr;
  long expire_at = -1;
  bool return_nan = false;
  bool stationary = false;  // what IsStationary reports

  [[nodiscard]] int num_joints() const override { return 2; }
  [[nodiscard]] bool IsStationary() const override { return stationary; }

  bool Evaluate(const Eigen::Ref<const Eigen::MatrixXd>& traj, double dt,
                Eigen::Ref<Eigen::VectorXd> costs) override {
    ++evaluations;
    if (cancel != nullptr && evaluations == cancel_at) cancel->store(true);
    if (expire != nullptr && evaluations == expire_at) {
      expire->deadline = std::chrono::steady_clock::now();
    }
    bool valid = true;
    const Eigen::Index n = traj.cols();
    for (Eigen::Index t = 0; t < n; ++t) {
      const double x = traj(0, t);
      const double y = traj(1, t);
      for (int d = 0; d < 2; ++d) {
        worst_limit_violation =
            std::max({worst_limit_violation, lower[d] - traj(d, t), traj(d, t) - upper[d]});
      }
      double c = lift * (upper[1] + 1.0 - y);
      for (const Disc& disc : discs) {
        const double dist = std::hypot(x - disc.x, y - disc.y);
        c += weight * std::max(0.0, disc.r + margin - dist);
        valid = valid && dist >= disc.r;
      }
      costs[t] = c;
    }
    for (Eigen::Index t = 1; t + 1 < n; ++t) {
      const Eigen::Vector2d acc =
          (traj.col(t + 1) - 2.0 * traj.col(t) + traj.col(t - 1)) / (dt * dt);
      costs[t] += smoothness * dt * acc.squaredNorm();
    }
    if (return_nan) costs[n / 2] = std::numeric_limits<double>::quiet_NaN();
    return valid;
  }

  [[nodiscard]] bool IsValid(const Eigen::Ref<const Eigen::VectorXd>& q) override {
    for (const Disc& disc : discs) {
      if (std::hypot(q[0] - disc.x, q[1] - disc.y) < disc.r) return false;
    }
    return true;
  }
};

StompParams TwoDParams() {
  StompParams p;
  p.waypoints = 40;
  p.rollouts = 10;
  p.reused_rollouts = 5;
  p.iterations = 150;
  p.stddev = {0.3, 0.3};
  p.duration = 1.0;
  p.seed = 7;
  return p;
}

Stomp TwoDStomp(const StompParams& p = TwoDParams()) {
  return Stomp(p, Eigen::Vector2d::Constant(-0.5), Eigen::Vector2d::Constant(1.5));
}

DiscCost OneDisc() {
  DiscCost cost;
  cost.discs = {{0.5, 0.5, 0.2}};
  return cost;
}

// ---------------------------------------------------------------------------------------------
// The matrices.

TEST(StompMatricesTest, RInverseIsSymmetricPositiveDefiniteWithMaxOne) {
  for (int n : {7, 20, 50, 64, 100}) {
    StompParams p = TwoDParams();
    p.waypoints = n;
    const Stomp stomp = TwoDStomp(p);
    const Eigen::MatrixXd& Rinv = stomp.R_inverse();
    ASSERT_EQ(Rinv.rows(), n);
    EXPECT_TRUE(Rinv.isApprox(Rinv.transpose(), 1e-14));
    EXPECT_NEAR(Rinv.cwiseAbs().maxCoeff(), 1.0, 1e-15);
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(Rinv);
    EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0) << "N = " << n;
    EXPECT_TRUE((stomp.R() * Rinv).isIdentity(1e-6)) << "N = " << n;
  }
}

// Same construction as reference/stomp.md section 7 (padded R, N = 50): sqrt(diag R^-1) at
// t = 0, 1, N/4, N/2 and the gain of the unpinned M on a constant update at t = 0, N/4, N/2.
TEST(StompMatricesTest, MatchesTheReferenceTableForFiftyWaypoints) {
  StompParams p = TwoDParams();
  p.waypoints = 50;
  const Stomp stomp = TwoDStomp(p);
  const Eigen::VectorXd sd = stomp.R_inverse().diagonal().cwiseSqrt();
  EXPECT_NEAR(sd[0], 0.031, 0.001);
  EXPECT_NEAR(sd[1], 0.071, 0.001);
  EXPECT_NEAR(sd[12], 0.671, 0.01);
  EXPECT_NEAR(sd[25], 1.0, 0.002);
  const Eigen::VectorXd gain = stomp.smoothing_matrix_unpinned() * Eigen::VectorXd::Ones(50);
  EXPECT_NEAR(gain[0], 0.050, 0.002);
  EXPECT_NEAR(gain[12], 1.21, 0.02);
  EXPECT_NEAR(gain[25], 1.77, 0.02);
}

TEST(StompMatricesTest, SmoothingMatrixHasDiagonalOneOverNAndPinnedEnds) {
  const Stomp stomp = TwoDStomp();
  const int n = stomp.params().waypoints;
  const Eigen::MatrixXd& M0 = stomp.smoothing_matrix_unpinned();
  // Each column is scaled by its diagonal element (as ros-industrial/stomp and the original
  // code do). Note: near the ends a column's maximum lies off the diagonal, so "max element 1/N"
  // holds only mid-trajectory.
  for (int t = 0; t < n; ++t) EXPECT_NEAR(M0(t, t), 1.0 / n, 1e-15);
  EXPECT_NEAR(M0.col(n / 2).maxCoeff(), 1.0 / n, 1e-15);
  const Eigen::MatrixXd& M = stomp.smoothing_matrix();
  EXPECT_TRUE(M.row(0).isApprox(Eigen::RowVectorXd::Unit(n, 0)));
  EXPECT_TRUE(M.row(n - 1).isApprox(Eigen::RowVectorXd::Unit(n, n - 1)));
  EXPECT_TRUE(M.middleRows(1, n - 2).isApprox(M0.middleRows(1, n - 2)));
}

TEST(StompMatricesTest, NoiseHasExactZeroEndpointsAndCovarianceSigmaSquaredRInverse) {
  StompParams p = TwoDParams();
  p.waypoints = 20;
  p.stddev = {0.5, 0.1};
  const Stomp stomp = TwoDStomp(p);
  std::mt19937_64 rng(99);
  Eigen::MatrixXd z(2, 20), noise(2, 20);
  const int samples = 40000;
  Eigen::MatrixXd cov0 = Eigen::MatrixXd::Zero(20, 20);
  Eigen::MatrixXd cov1 = Eigen::MatrixXd::Zero(20, 20);
  for (int s = 0; s < samples; ++s) {
    stomp.SampleNoise(rng, 1.0, z, noise);
    ASSERT_EQ(noise(0, 0), 0.0);
    ASSERT_EQ(noise(1, 0), 0.0);
    ASSERT_EQ(noise(0, 19), 0.0);
    ASSERT_EQ(noise(1, 19), 0.0);
    cov0 += noise.row(0).transpose() * noise.row(0);
    cov1 += noise.row(1).transpose() * noise.row(1);
  }
  cov0 /= samples;
  cov1 /= samples;
  // Interior block: sigma^2 R^-1 (the endpoints were zeroed on purpose).
  const Eigen::MatrixXd expected = stomp.R_inverse().block(1, 1, 18, 18);
  EXPECT_LT((cov0.block(1, 1, 18, 18) / 0.25 - expected).cwiseAbs().maxCoeff(), 0.04);
  EXPECT_LT((cov1.block(1, 1, 18, 18) / 0.01 - expected).cwiseAbs().maxCoeff(), 0.04);
  // sigma is the peak mid-trajectory standard deviation.
  EXPECT_NEAR(std::sqrt(cov0(10, 10)), 0.5, 0.02);
}

TEST(StompMatricesTest, PerTimestepProbabilitiesSumToOne) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0.0, 50.0);
  Eigen::MatrixXd costs(30, 12);
  for (Eigen::Index i = 0; i < costs.size(); ++i) costs.data()[i] = u(rng);
  costs.row(3).setConstant(4.0);                         // all equal: uniform
  costs.row(4) << 1, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11;  // a tie at the minimum
  Eigen::MatrixXd p(30, 12);
  Stomp::ComputeProbabilities(costs, 10.0, p);
  for (Eigen::Index t = 0; t < costs.rows(); ++t) {
    EXPECT_NEAR(p.row(t).sum(), 1.0, 1e-12);
    EXPECT_GE(p.row(t).minCoeff(), 0.0);
    Eigen::Index best = 0;
    costs.row(t).minCoeff(&best);
    EXPECT_EQ(p(t, best), p.row(t).maxCoeff());
  }
  EXPECT_TRUE(p.row(3).isApproxToConstant(1.0 / 12));
  EXPECT_DOUBLE_EQ(p(4, 0), p(4, 1));
  // A rollout with a non-finite cost gets no weight and leaves the others' normalisation alone.
  Eigen::MatrixXd broken = costs;
  broken(0, 5) = std::numeric_limits<double>::infinity();
  broken(1, 7) = std::numeric_limits<double>::quiet_NaN();
  broken.row(2).setConstant(std::numeric_limits<double>::quiet_NaN());
  Eigen::MatrixXd q(30, 12);
  Stomp::ComputeProbabilities(broken, 10.0, q);
  EXPECT_EQ(q(0, 5), 0.0);
  EXPECT_EQ(q(1, 7), 0.0);
  EXPECT_TRUE(q.row(2).isApproxToConstant(1.0 / 12));
  for (Eigen::Index t = 0; t < q.rows(); ++t) EXPECT_NEAR(q.row(t).sum(), 1.0, 1e-12);
  // Larger h concentrates the weight on the best rollout.
  Eigen::MatrixXd sharp(30, 12);
  Stomp::ComputeProbabilities(costs, 50.0, sharp);
  EXPECT_GT(sharp.row(0).maxCoeff(), p.row(0).maxCoeff());
}

// ---------------------------------------------------------------------------------------------
// Solving.

TEST(StompTest, SolvesTheTwoDimensionalDiscProblem) {
  const Stomp stomp = TwoDStomp();
  DiscCost cost = OneDisc();
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  StompWorkspace ws;
  const StompResult r = stomp.Solve(seed, cost, Termination{}, ws);
  EXPECT_EQ(r.status, StompStatus::kSolved) << r.message;
  EXPECT_FALSE(r.seed_valid);
  EXPECT_TRUE(r.valid);
  EXPECT_LT(r.cost, 0.1 * r.seed_cost);
  for (int t = 0; t < seed.cols(); ++t) {
    EXPECT_GE(std::hypot(r.trajectory(0, t) - 0.5, r.trajectory(1, t) - 0.5), 0.2);
  }
  EXPECT_EQ(r.iterations, 150);
  EXPECT_EQ(static_cast<int>(r.cost_history.size()), 150);
  EXPECT_LE(cost.worst_limit_violation, 0.0);
}

TEST(StompTest, StartAndGoalStayBitForBit) {
  const Stomp stomp = TwoDStomp();
  DiscCost cost = OneDisc();
  // Values with long mantissas and a negative zero, which "+ 0.0" would turn positive.
  const Eigen::Vector2d start(0.1234567890123456, -0.0);
  const Eigen::Vector2d goal(0.9876543210987654, 0.7777777777777777);
  const Eigen::MatrixXd seed = stomp.StraightLine(start, goal);
  StompWorkspace ws;
  const StompResult r = stomp.Solve(seed, cost, Termination{}, ws);
  ASSERT_TRUE(r.valid) << r.message;
  // Bit for bit (a -0.0 stays -0.0), which == on doubles would not tell.
  const auto bits = [](double v) {
    uint64_t b = 0;
    std::memcpy(&b, &v, sizeof(b));
    return b;
  };
  for (int d = 0; d < 2; ++d) {
    EXPECT_EQ(bits(r.trajectory(d, 0)), bits(start[d]));
    EXPECT_EQ(bits(r.trajectory(d, seed.cols() - 1)), bits(goal[d]));
  }
  EXPECT_TRUE(std::signbit(r.trajectory(1, 0)));
}

TEST(StompTest, JointLimitsAreNeverExceeded) {
  StompParams p = TwoDParams();
  p.stddev = {0.5, 0.8};
  const Eigen::Vector2d lower(-0.2, 0.3), upper(1.2, 0.8);
  const Stomp stomp(p, lower, upper);
  DiscCost cost;
  cost.lower = lower;
  cost.upper = upper;
  cost.lift = 10.0;  // wants y as high as possible
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  StompWorkspace ws;
  const StompResult r = stomp.Solve(seed, cost, Termination{}, ws);
  EXPECT_EQ(r.status, StompStatus::kSolved);
  EXPECT_LE(cost.worst_limit_violation, 0.0);  // no rollout and no mean left the box
  EXPECT_LE(r.trajectory.row(1).maxCoeff(), 0.8);
  EXPECT_GE(r.trajectory.row(0).minCoeff(), -0.2);
  EXPECT_GT(r.trajectory(1, 20), 0.75);  // the limit was actually pressed against
  EXPECT_LT(r.cost, r.seed_cost);
}

TEST(StompTest, AValidSeedNeverGetsWorse) {
  // The straight line is optimal here (no obstacle near it, zero acceleration): every update can
  // only make it worse, so STOMP must hand back a trajectory at most as costly.
  for (uint64_t seed_value = 1; seed_value <= 8; ++seed_value) {
    StompParams p = TwoDParams();
    p.iterations = 30;
    p.stddev = {0.4, 0.4};
    const Stomp stomp = TwoDStomp(p);
    DiscCost cost;
    cost.discs = {{0.5, 0.2, 0.1}};
    cost.smoothness = 1e-3;
    const Eigen::MatrixXd seed =
        stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
    StompWorkspace ws;
    const StompResult r = stomp.Solve(seed, cost, Termination{}, ws, SolveOptions{seed_value, {}});
    ASSERT_TRUE(r.seed_valid);
    EXPECT_TRUE(r.valid);
    EXPECT_EQ(r.status, StompStatus::kSolved);
    EXPECT_LE(r.cost, r.seed_cost) << "rng seed " << seed_value;
  }
  // A valid but wasteful seed (a detour) improves and stays valid.
  const Stomp stomp = TwoDStomp();
  DiscCost cost = OneDisc();
  cost.smoothness = 1e-2;
  Eigen::MatrixXd detour = stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  for (int t = 0; t < detour.cols(); ++t) {
    detour(1, t) += 0.6 * std::sin(kPi * t / (detour.cols() - 1));
  }
  StompWorkspace ws;
  const StompResult r = stomp.Solve(detour, cost, Termination{}, ws);
  ASSERT_TRUE(r.seed_valid);
  EXPECT_TRUE(r.valid);
  EXPECT_LT(r.cost, r.seed_cost);
}

TEST(StompTest, ZeroIterationsReturnTheSeed) {
  StompParams p = TwoDParams();
  p.iterations = 0;
  const Stomp stomp = TwoDStomp(p);
  DiscCost cost = OneDisc();
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.0), Eigen::Vector2d(1.0, 0.0));
  StompWorkspace ws;
  const StompResult r = stomp.Solve(seed, cost, Termination{}, ws);
  EXPECT_EQ(r.status, StompStatus::kSolved);
  EXPECT_EQ(r.iterations, 0);
  EXPECT_EQ(r.trajectory, seed);
  EXPECT_EQ(r.cost, r.seed_cost);
}

TEST(StompTest, DurationOverrideSetsTheTimeStep) {
  const Stomp stomp = TwoDStomp();
  DiscCost cost = OneDisc();
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  StompWorkspace ws;
  SolveOptions options;
  options.duration = 3.9;
  const StompResult r = stomp.Solve(seed, cost, Termination{}, ws, options);
  EXPECT_DOUBLE_EQ(r.dt, 3.9 / 39);
  EXPECT_DOUBLE_EQ(stomp.Solve(seed, cost, Termination{}, ws).dt, stomp.dt());
  options.duration = 0.0;
  EXPECT_THAT([&] { static_cast<void>(stomp.Solve(seed, cost, Termination{}, ws, options)); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("duration")));
}

TEST(StompTest, CancelIsHonouredBetweenIterations) {
  const Stomp stomp = TwoDStomp();
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  StompWorkspace ws;
  std::atomic<bool> cancel{true};
  Termination termination;
  termination.cancel = &cancel;
  DiscCost cost = OneDisc();
  StompResult r = stomp.Solve(seed, cost, termination, ws);
  EXPECT_EQ(r.status, StompStatus::kCancelled);
  EXPECT_EQ(r.iterations, 0);
  EXPECT_FALSE(r.valid);
  EXPECT_EQ(r.trajectory, seed);
  EXPECT_THAT(r.message, HasSubstr("cancelled"));

  // Raised in the last evaluation of the second iteration, its updated mean's (evaluations: 1
  // seed, 11 in the first iteration, 16 in each later one): that iteration completes and the
  // solve stops before the third.
  cancel = false;
  cost.evaluations = 0;
  cost.cancel = &cancel;
  cost.cancel_at = 1 + 11 + 16;
  r = stomp.Solve(seed, cost, termination, ws);
  EXPECT_EQ(r.status, StompStatus::kCancelled);
  EXPECT_EQ(r.iterations, 2);
  EXPECT_EQ(cost.evaluations, 1 + 11 + 16);
  EXPECT_THAT(r.message, HasSubstr("cancelled after 2 iterations;"));
}

// Evaluations before iteration k (0-based) of a TwoDParams-shaped solve with `rollouts` new
// rollouts and 5 kept ones: the seed, then rollouts + 1 in the first iteration (the updated mean
// is the + 1) and rollouts + 5 + 1 in each later one.
long EvaluationsBefore(int k, int rollouts) {
  return k == 0 ? 1 : 1 + (rollouts + 1) + static_cast<long>(k - 1) * (rollouts + 6);
}

// What the flag or the deadline may stop must look exactly like a solve capped at the
// iterations it completed.
void ExpectSameAsCapped(const StompResult& r, const StompResult& capped) {
  EXPECT_EQ(r.trajectory, capped.trajectory);
  EXPECT_EQ(r.cost, capped.cost);
  EXPECT_EQ(r.valid, capped.valid);
  EXPECT_EQ(r.best_iteration, capped.best_iteration);
  EXPECT_EQ(r.cost_history, capped.cost_history);
  EXPECT_EQ(r.seed_cost, capped.seed_cost);
}

TEST(StompTest, CancelInsideAnIterationDiscardsItAndStopsAtOnce) {
  const Eigen::MatrixXd seed =
      TwoDStomp().StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  // 100 rollouts: the noise comes in several chunks.
  for (int rollouts : {10, 100}) {
    StompParams p = TwoDParams();
    p.rollouts = rollouts;
    const Stomp stomp = TwoDStomp(p);
    for (int k : {0, 1, 6, 40}) {
      // The flag goes up in the 3rd new rollout's evaluation, in the last new one's, or (after
      // the first iteration) in the 2nd re-costed kept rollout's.
      for (int j : {3, rollouts, rollouts + 2}) {
        if (k == 0 && j > rollouts) continue;
        SCOPED_TRACE(::testing::Message() << rollouts << " rollouts, k = " << k << ", j = " << j);
        std::atomic<bool> cancel{false};
        Termination termination;
        termination.cancel = &cancel;
        DiscCost cost = OneDisc();
        cost.cancel = &cancel;
        cost.cancel_at = EvaluationsBefore(k, rollouts) + j;
        StompWorkspace ws;
        const StompResult r = stomp.Solve(seed, cost, termination, ws);
        EXPECT_EQ(r.status, StompStatus::kCancelled);
        EXPECT_EQ(r.iterations, k);
        // Not one evaluation after the one that raised the flag (a whole iteration is 16 or 106).
        EXPECT_EQ(cost.evaluations, cost.cancel_at);
        const int due = k == 0 ? rollouts : rollouts + 5;
        EXPECT_THAT(
            r.message,
            HasSubstr("cancelled after " + std::to_string(k) + " iterations (iteration " +
                      std::to_string(k + 1) + " was cut short after " + std::to_string(j) +
                      " of its " + std::to_string(due) + " rollout evaluations and discarded)"));

        Termination cap;
        cap.max_iterations = k;
        DiscCost fresh = OneDisc();
        StompWorkspace capped_ws;
        const StompResult capped = stomp.Solve(seed, fresh, cap, capped_ws);
        EXPECT_EQ(capped.iterations, k);
        ExpectSameAsCapped(r, capped);
        if (k == 40) {
          EXPECT_TRUE(r.valid);  // the best valid trajectory so far, not the seed
        }
      }
    }
  }
}

TEST(StompTest, DeadlinePassingInsideAnIterationDiscardsIt) {
  const Stomp stomp = TwoDStomp();
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  for (int k : {0, 5, 30}) {
    for (int j : {1, 12}) {  // a new rollout, a re-costed kept one
      if (k == 0 && j > 10) continue;
      SCOPED_TRACE(::testing::Message() << "k = " << k << ", j = " << j);
      // The deadline starts an hour away; the cost moves it to "now" mid-iteration.
      Termination termination;
      termination.deadline = std::chrono::steady_clock::now() + std::chrono::hours(1);
      DiscCost cost = OneDisc();
      cost.expire = &termination;
      cost.expire_at = EvaluationsBefore(k, 10) + j;
      StompWorkspace ws;
      const StompResult r = stomp.Solve(seed, cost, termination, ws, SolveOptions{11, {}});
      EXPECT_EQ(r.status, StompStatus::kOutOfTime);
      EXPECT_EQ(r.iterations, k);
      EXPECT_EQ(cost.evaluations, cost.expire_at);
      EXPECT_THAT(r.message,
                  HasSubstr("deadline reached after " + std::to_string(k) +
                            " iterations (iteration " + std::to_string(k + 1) + " was cut short"));
      Termination cap;
      cap.max_iterations = k;
      DiscCost fresh = OneDisc();
      StompWorkspace capped_ws;
      ExpectSameAsCapped(r, stomp.Solve(seed, fresh, cap, capped_ws, SolveOptions{11, {}}));
    }
  }
}

TEST(StompTest, AWorkspaceCutShortMidIterationLeavesTheNextSolveUnchanged) {
  // MultiTaskReplanner reuses a task's workspace every tick and seeds it with the last result.
  const Stomp stomp = TwoDStomp();
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  std::atomic<bool> cancel{false};
  Termination termination;
  termination.cancel = &cancel;
  DiscCost cost = OneDisc();
  cost.cancel = &cancel;
  cost.cancel_at = EvaluationsBefore(8, 10) + 13;  // among the re-costed kept rollouts
  StompWorkspace ws;
  const StompResult cut = stomp.Solve(seed, cost, termination, ws);
  ASSERT_EQ(cut.status, StompStatus::kCancelled);
  ASSERT_EQ(cut.iterations, 8);

  // The warm start: the cut result seeds the next solve in the same workspace.
  DiscCost again = OneDisc();
  const StompResult next = stomp.Solve(cut.trajectory, again, Termination{}, ws);
  DiscCost fresh_cost = OneDisc();
  StompWorkspace fresh_ws;
  const StompResult reference = stomp.Solve(cut.trajectory, fresh_cost, Termination{}, fresh_ws);
  EXPECT_EQ(next.status, StompStatus::kSolved);
  EXPECT_EQ(next.trajectory, reference.trajectory);
  EXPECT_EQ(next.cost_history, reference.cost_history);
  EXPECT_EQ(again.evaluations, fresh_cost.evaluations);
}

TEST(StompTest, PollingTheTerminationChangesNoResult) {
  // A cancel flag that stays down and a far deadline are polled throughout, and must not move a
  // bit of the result (no random numbers drawn, no order changed), chunked noise included.
  for (int rollouts : {10, 24, 25, 100}) {
    StompParams p = TwoDParams();
    p.rollouts = rollouts;
    p.iterations = 40;
    const Stomp stomp = TwoDStomp(p);
    const Eigen::MatrixXd seed =
        stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
    std::atomic<bool> cancel{false};
    Termination polled;
    polled.cancel = &cancel;
    polled.deadline = std::chrono::steady_clock::now() + std::chrono::hours(1);
    DiscCost c1 = OneDisc();
    DiscCost c2 = OneDisc();
    StompWorkspace w1, w2;
    const StompResult a = stomp.Solve(seed, c1, Termination{}, w1);
    const StompResult b = stomp.Solve(seed, c2, polled, w2);
    EXPECT_EQ(b.status, a.status) << rollouts << " rollouts";
    EXPECT_EQ(b.iterations, 40);
    EXPECT_EQ(b.trajectory, a.trajectory) << rollouts << " rollouts";
    EXPECT_EQ(b.cost_history, a.cost_history) << rollouts << " rollouts";
    EXPECT_EQ(c1.evaluations, c2.evaluations);
    EXPECT_EQ(b.message, a.message);
  }
}

TEST(StompTest, DeadlineIsHonoured) {
  const Stomp stomp = TwoDStomp();
  DiscCost cost;
  cost.discs = {{0.5, 0.2, 0.1}};
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  StompWorkspace ws;
  Termination past;
  past.deadline = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  StompResult r = stomp.Solve(seed, cost, past, ws);
  EXPECT_EQ(r.status, StompStatus::kOutOfTime);
  EXPECT_EQ(r.iterations, 0);
  EXPECT_TRUE(r.valid);  // the valid seed is still the answer
  EXPECT_THAT(r.message, HasSubstr("deadline"));
  Termination future;
  future.deadline = std::chrono::steady_clock::now() + std::chrono::hours(1);
  future.max_iterations = 12;
  r = stomp.Solve(seed, cost, future, ws);
  EXPECT_EQ(r.status, StompStatus::kSolved);
  EXPECT_EQ(r.iterations, 12);
  // Cancel wins over a passed deadline.
  std::atomic<bool> cancel{true};
  past.cancel = &cancel;
  EXPECT_EQ(stomp.Solve(seed, cost, past, ws).status, StompStatus::kCancelled);
}

TEST(StompTest, DeterministicForASeedAndSafeInParallel) {
  const Stomp stomp = TwoDStomp();
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  const auto run = [&](uint64_t rng_seed) {
    DiscCost cost = OneDisc();
    StompWorkspace ws;
    return stomp.Solve(seed, cost, Termination{}, ws, SolveOptions{rng_seed, {}});
  };
  const StompResult a = run(3);
  const StompResult b = run(3);
  EXPECT_EQ(a.trajectory, b.trajectory);
  EXPECT_EQ(a.cost_history, b.cost_history);
  EXPECT_EQ(a.rng_seed, 3u);
  EXPECT_NE(run(4).trajectory, a.trajectory);
  // Two instances at once on one shared Stomp, each with its own workspace and cost.
  StompResult parallel[2];
  std::thread threads[2];
  for (int i = 0; i < 2; ++i) threads[i] = std::thread([&, i] { parallel[i] = run(3 + i); });
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(parallel[0].trajectory, a.trajectory);
  EXPECT_EQ(parallel[1].trajectory, run(4).trajectory);
  // A reused workspace gives the same answer as a fresh one.
  DiscCost cost = OneDisc();
  StompWorkspace ws;
  static_cast<void>(stomp.Solve(seed, cost, Termination{}, ws, SolveOptions{9, {}}));
  EXPECT_EQ(stomp.Solve(seed, cost, Termination{}, ws, SolveOptions{3, {}}).trajectory,
            a.trajectory);
}

TEST(StompTest, RecostingReusedRolloutsChangesNothingForAFixedCost) {
  StompParams p = TwoDParams();
  const Stomp recost = TwoDStomp(p);
  p.recost_reused = false;
  const Stomp cached = TwoDStomp(p);
  const Eigen::MatrixXd seed =
      recost.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  DiscCost c1 = OneDisc();
  DiscCost c2 = OneDisc();
  StompWorkspace w1, w2;
  const StompResult a = recost.Solve(seed, c1, Termination{}, w1);
  const StompResult b = cached.Solve(seed, c2, Termination{}, w2);
  EXPECT_EQ(a.trajectory, b.trajectory);
  EXPECT_EQ(c1.evaluations, 1 + 150 * 11 + 149 * 5);  // re-costed: 5 more per later iteration
  EXPECT_EQ(c2.evaluations, 1 + 150 * 11);
}

TEST(StompTest, AStationaryCostIsNotRecostedAndGivesTheSameResult) {
  const StompParams p = TwoDParams();
  const Stomp stomp = TwoDStomp(p);
  const Eigen::MatrixXd seed =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  DiscCost changing = OneDisc();
  DiscCost fixed = OneDisc();
  fixed.stationary = true;
  StompWorkspace w1, w2;
  const StompResult a = stomp.Solve(seed, changing, Termination{}, w1);
  const StompResult b = stomp.Solve(seed, fixed, Termination{}, w2);
  EXPECT_EQ(a.trajectory, b.trajectory);
  EXPECT_EQ(a.cost_history, b.cost_history);
  EXPECT_EQ(changing.evaluations, 1 + 150 * 11 + 149 * 5);  // kept rollouts re-costed
  EXPECT_EQ(fixed.evaluations, 1 + 150 * 11);               // kept rollouts reuse their costs
}

TEST(StompTest, RobotCostIsStationaryAndItsSolveIterationsAllocateNothing) {
  const Scene scene = LoadScene(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
  auto robot = std::make_shared<const RobotModel>(MakeRobotModel(scene));
  auto sdf = std::make_shared<const SignedDistanceField>(BuildSceneDistanceField(scene, *robot));
  // A human blob over the table, so the interference lookups run too.
  occupancy::GridSpec grid;
  grid.origin = Eigen::Vector3d(-1.0, -2.0, 0.0);
  grid.dims = Eigen::Vector3i(40, 40, 40);
  grid.voxel_size = 0.05;
  Eigen::VectorXf v = Eigen::VectorXf::Zero(grid.size());
  const Eigen::AlignedBox3d blob(Eigen::Vector3d(-0.4, -1.2, 0.7), Eigen::Vector3d(0.5, -0.6, 1.3));
  for (int64_t i = 0; i < grid.size(); ++i) v[i] = blob.contains(grid.Center(i)) ? 0.5f : 0.0f;
  auto field = std::make_shared<const InterferenceField>(grid, std::move(v));
  const TrajectoryCost cost(robot, sdf, CostParams{}, field);
  RobotStompCost adapter(cost);
  EXPECT_TRUE(adapter.IsStationary());
  const Eigen::VectorXd goal = robot->UnwrapNear(scene.goals[1].configuration, scene.start);
  // The waypoint counts of `foresight bench tick`: 32 (the default), 64 and 128.
  for (int waypoints : {32, 64, 128}) {
    SCOPED_TRACE("waypoints " + std::to_string(waypoints));
    StompParams params;
    params.waypoints = waypoints;
    long allocations[2] = {0, 0};
    int index = 0;
    for (int iterations : {3, 30}) {
      params.iterations = iterations;
      const Stomp stomp(WithRobotNoise(params, *robot), robot->lower_limits(),
                        robot->upper_limits());
      const Eigen::MatrixXd seed = stomp.StraightLine(scene.start, goal);
      StompWorkspace ws;
      StompResult result;
      stomp.SolveInto(seed, adapter, Termination{}, ws, SolveOptions{}, &result);  // sizes all
      {
        testing::MallocCounter counter;
        Eigen::internal::set_is_malloc_allowed(false);
        stomp.SolveInto(seed, adapter, Termination{}, ws, SolveOptions{}, &result);
        Eigen::internal::set_is_malloc_allowed(true);
        allocations[index++] = counter.count();
      }
      EXPECT_EQ(result.iterations, iterations);
      EXPECT_GT(adapter.last_breakdown().total, 0.0);
    }
    // Only the closing message allocates, the same amount however many iterations (each 11 cost
    // evaluations of the 7-DoF arm against the distance field and the human field) ran.
    if (testing::MallocCounter::supported()) {
      EXPECT_EQ(allocations[0], allocations[1]);
    }
  }
}

TEST(StompTest, IterationsAllocateNothing) {
  StompParams p = TwoDParams();
  const Eigen::MatrixXd seed =
      TwoDStomp(p).StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));
  // Also with a cancel flag and a deadline polled inside every iteration (neither fires).
  std::atomic<bool> cancel{false};
  Termination polled;
  polled.cancel = &cancel;
  polled.deadline = std::chrono::steady_clock::now() + std::chrono::hours(1);
  const Termination none;
  for (const Termination* termination : {&none, static_cast<const Termination*>(&polled)}) {
    long allocations[2] = {0, 0};
    int index = 0;
    for (int iterations : {5, 60}) {
      p.iterations = iterations;
      const Stomp stomp = TwoDStomp(p);
      DiscCost cost = OneDisc();
      StompWorkspace ws;
      StompResult result;
      stomp.SolveInto(seed, cost, *termination, ws, SolveOptions{}, &result);  // sizes everything
      {
        testing::MallocCounter counter;
        Eigen::internal::set_is_malloc_allowed(false);
        stomp.SolveInto(seed, cost, *termination, ws, SolveOptions{}, &result);
        Eigen::internal::set_is_malloc_allowed(true);
        allocations[index++] = counter.count();
      }
      EXPECT_EQ(result.iterations, iterations);
    }
    // Only the closing message allocates, the same amount however many iterations ran.
    if (testing::MallocCounter::supported()) {
      EXPECT_EQ(allocations[0], allocations[1]);
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Bad input: a status and a message, never a crash.

TEST(StompTest, BadValuesBecomeStatuses) {
  const Stomp stomp = TwoDStomp();
  StompWorkspace ws;
  DiscCost cost = OneDisc();
  Eigen::MatrixXd seed = stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(1.0, 0.5));

  Eigen::MatrixXd nan_start = seed;
  nan_start(1, 0) = std::numeric_limits<double>::quiet_NaN();
  StompResult r = stomp.Solve(nan_start, cost, Termination{}, ws);
  EXPECT_EQ(r.status, StompStatus::kInvalidInput);
  EXPECT_THAT(r.message, HasSubstr("waypoint 0 joint 1 is not finite"));

  Eigen::MatrixXd far_goal =
      stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(2.0, 0.5));
  r = stomp.Solve(far_goal, cost, Termination{}, ws);
  EXPECT_EQ(r.status, StompStatus::kInvalidInput);
  EXPECT_THAT(r.message, HasSubstr("goal joint 0 = 2 outside its limits [-0.5, 1.5]"));

  r = stomp.Solve(stomp.StraightLine(Eigen::Vector2d(0.5, 0.45), Eigen::Vector2d(1.0, 0.5)), cost,
                  Termination{}, ws);
  EXPECT_EQ(r.status, StompStatus::kStartInCollision);
  r = stomp.Solve(stomp.StraightLine(Eigen::Vector2d(0.0, 0.5), Eigen::Vector2d(0.55, 0.5)), cost,
                  Termination{}, ws);
  EXPECT_EQ(r.status, StompStatus::kGoalInCollision);
  EXPECT_THAT(r.message, HasSubstr("goal configuration is in collision"));

  cost.return_nan = true;
  r = stomp.Solve(seed, cost, Termination{}, ws);
  EXPECT_EQ(r.status, StompStatus::kInvalidInput);
  EXPECT_THAT(r.message, HasSubstr("not finite"));

  EXPECT_THAT(
      [&] {
        static_cast<void>(stomp.Solve(Eigen::MatrixXd::Zero(2, 10), cost, Termination{}, ws));
      },
      ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("2 x 40 seed")));
}

TEST(StompTest, ParamsAreValidatedAgainstTheDof) {
  const Eigen::VectorXd lo = Eigen::VectorXd::Constant(7, -1.0);
  const Eigen::VectorXd hi = Eigen::VectorXd::Constant(7, 1.0);
  StompParams p;
  EXPECT_TRUE(p.stddev.empty());  // kDefaultStddev for every joint, whatever their number
  EXPECT_NO_THROW(Stomp(p, lo, hi));
  EXPECT_NO_THROW(Stomp(p, lo.head(6), hi.head(6)));
  p.stddev = {0.1, 0.2, 0.3};
  EXPECT_THAT([&] { Stomp s(p, lo, hi); }, ::testing::ThrowsMessage<std::invalid_argument>(
                                               HasSubstr("stddev has 3 entries for 7 joints")));
  p = StompParams{};
  p.waypoints = 5;
  EXPECT_THAT([&] { Stomp s(p, lo, hi); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("waypoints must be >= 7")));
  p = StompParams{};
  p.h = 0.0;
  EXPECT_THROW(Stomp(p, lo, hi), std::invalid_argument);
  p = StompParams{};
  p.stddev.assign(7, 0.3);
  p.stddev[2] = -0.1;
  EXPECT_THAT([&] { Stomp s(p, lo, hi); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("stddev[2]")));
  p = StompParams{};
  p.stddev_decay = 1.5;
  EXPECT_THROW(Stomp(p, lo, hi), std::invalid_argument);
  p = StompParams{};
  p.rollouts = 0;
  EXPECT_THROW(Stomp(p, lo, hi), std::invalid_argument);
  p = StompParams{};
  Eigen::VectorXd bad_hi = hi;
  bad_hi[4] = -2.0;
  EXPECT_THAT([&] { Stomp s(p, lo, bad_hi); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("joint 4")));
  EXPECT_THROW(Stomp(p, lo, Eigen::VectorXd::Constant(6, 1.0)), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------
// The 7-DoF arm at the table.

TEST(StompRobotTest, LiftsTheArmOverTheTable) {
  const Scene scene = LoadScene(std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json");
  auto robot = std::make_shared<const RobotModel>(MakeRobotModel(scene));
  StompParams params;
  params.iterations = 150;
  const Stomp stomp(params, robot->lower_limits(), robot->upper_limits());
  const Eigen::VectorXd goal = robot->UnwrapNear(scene.goals[1].configuration, scene.start);
  const Eigen::MatrixXd seed = stomp.StraightLine(scene.start, goal);
  // Half way to cup 2 the straight line sweeps the gripper through the table top.
  auto sdf = std::make_shared<const SignedDistanceField>(BuildSceneDistanceField(scene, *robot));
  const TrajectoryCost cost(robot, sdf, CostParams{});
  RobotStompCost adapter(cost);
  StompWorkspace ws;
  const StompResult r = stomp.Solve(seed, adapter, Termination{}, ws);
  EXPECT_FALSE(r.seed_valid);
  EXPECT_EQ(r.status, StompStatus::kSolved) << r.message;
  EXPECT_LT(r.cost, r.seed_cost);
  const CostBreakdown b = cost.Evaluate(r.trajectory, stomp.dt());
  EXPECT_TRUE(b.valid());
  EXPECT_EQ(b.colliding_waypoints, 0);
  EXPECT_EQ(r.trajectory.col(0), scene.start);
  EXPECT_EQ(r.trajectory.col(params.waypoints - 1), goal);
  for (int t = 0; t < params.waypoints; ++t) {
    EXPECT_TRUE(robot->WithinLimits(r.trajectory.col(t))) << "waypoint " << t;
  }
  // The mean's cost history ends lower than it started.
  ASSERT_FALSE(r.cost_history.empty());
  EXPECT_LT(r.cost_history.back(), r.seed_cost);
}

}  // namespace
}  // namespace foresight::planning
