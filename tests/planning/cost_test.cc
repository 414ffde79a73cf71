// EIGEN_RUNTIME_NO_MALLOC must come before any Eigen header of this translation unit.
#define EIGEN_RUNTIME_NO_MALLOC
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>
#include <thread>
#include <vector>

#include "core/planning/robot_stomp_cost.h"
#include "core/planning/scene.h"
#include "core/planning/trajectory_cost.h"
#include "tests/testing/malloc_counter.h"
#include "tests/testing/robots.h"

namespace foresight::planning {
namespace {

using ::testing::HasSubstr;

std::string ScenePath() { return std::string(FORESIGHT_SOURCE_DIR) + "/scenes/pr2_two_cups.json"; }

struct Fixture {
  Scene scene = LoadScene(ScenePath());
  std::shared_ptr<const RobotModel> robot =
      std::make_shared<const RobotModel>(MakeRobotModel(scene));
  std::shared_ptr<const SignedDistanceField> sdf =
      std::make_shared<const SignedDistanceField>(BuildSceneDistanceField(scene, *robot));
};

const Fixture& Table() {
  static const Fixture* fixture = new Fixture();
  return *fixture;
}

// A field on the default occupancy grid with `value` in every voxel of `box`.
std::shared_ptr<const InterferenceField> BlockField(const Eigen::AlignedBox3d& box, float value) {
  occupancy::GridSpec grid;
  grid.origin = Eigen::Vector3d(-1.0, -2.0, 0.0);
  grid.dims = Eigen::Vector3i(50, 50, 40);
  grid.voxel_size = 0.05;
  Eigen::VectorXf v = Eigen::VectorXf::Zero(grid.size());
  for (int64_t i = 0; i < grid.size(); ++i) {
    if (box.contains(grid.Center(i))) v[i] = value;
  }
  return std::make_shared<const InterferenceField>(grid, std::move(v));
}

Eigen::MatrixXd Line(const Eigen::VectorXd& a, const Eigen::VectorXd& b, int n) {
  Eigen::MatrixXd m(a.size(), n);
  for (int t = 0; t < n; ++t) m.col(t) = a + (b - a) * (static_cast<double>(t) / (n - 1));
  return m;
}

// Straightforward re-implementation: every static sphere, every point, no shortcuts.
struct Naive {
  double penetration = 0.0;
  double occupancy = 0.0;
  bool collides = false;
};
Naive NaiveTerms(const RobotModel& robot, const SignedDistanceField& sdf,
                 const InterferenceField* field, double clearance, const Eigen::VectorXd& q) {
  FkWorkspace ws;
  robot.ForwardKinematics(q, ws);
  Eigen::Matrix3Xd centres(3, robot.spheres().size());
  robot.SphereCentresW(ws, centres);
  Naive n;
  for (size_t i = 0; i < robot.spheres().size(); ++i) {
    const CollisionSphere& s = robot.spheres()[i];
    if (!s.check_static) continue;
    const double d = sdf.Distance(centres.col(i));
    n.penetration += std::max(0.0, s.radius + clearance - d);
    n.collides = n.collides || d < s.radius;
  }
  if (field != nullptr) {
    Eigen::Matrix3Xd points(3, robot.points().size());
    robot.PointsW(ws, points);
    for (Eigen::Index i = 0; i < points.cols(); ++i) n.occupancy += field->At(points.col(i));
  }
  return n;
}

TEST(TrajectoryCostTest, MatchesANaiveEvaluationEverywhere) {
  const Fixture& f = Table();
  // The human's side of the table, filled with 0.6.
  auto field = BlockField(
      Eigen::AlignedBox3d(Eigen::Vector3d(-0.5, -1.3, 0.7), Eigen::Vector3d(0.6, -0.6, 1.4)), 0.6f);
  CostParams params;
  const TrajectoryCost cost(f.robot, f.sdf, params, field);
  CostWorkspace ws;
  std::mt19937_64 rng(21);
  int colliding = 0;
  int interfering = 0;
  for (int trial = 0; trial < 400; ++trial) {
    Eigen::VectorXd q(f.robot->dof());
    for (int j = 0; j < f.robot->dof(); ++j) {
      const double lo =
          std::isfinite(f.robot->lower_limits()[j]) ? f.robot->lower_limits()[j] : -3.14;
      const double hi =
          std::isfinite(f.robot->upper_limits()[j]) ? f.robot->upper_limits()[j] : 3.14;
      q[j] = std::uniform_real_distribution<double>(lo, hi)(rng);
    }
    const Naive n = NaiveTerms(*f.robot, *f.sdf, field.get(), params.clearance, q);
    bool collides = false;
    const double c = cost.StateCost(q, ws, &collides, nullptr);
    EXPECT_NEAR(c,
                params.obstacle_weight * n.penetration + params.interference_weight * n.occupancy,
                1e-9 * (1.0 + c));
    EXPECT_EQ(collides, n.collides);
    EXPECT_EQ(cost.IsValid(q, ws), !n.collides);
    colliding += n.collides ? 1 : 0;
    interfering += n.occupancy > 0 ? 1 : 0;
  }
  // The sample exercised both terms and both branches of the link skipping.
  EXPECT_GT(colliding, 20);
  EXPECT_LT(colliding, 380);
  EXPECT_GT(interfering, 20);
}

TEST(TrajectoryCostTest, InterferenceCountsRobotPointsInOccupiedVoxels) {
  const Fixture& f = Table();
  // Occupancy 0.5 around the start configuration's hand only.
  FkWorkspace fk;
  f.robot->ForwardKinematics(f.scene.start, fk);
  const Eigen::Vector3d hand = fk.p_WF[7];  // r_wrist_roll_link
  auto field = BlockField(Eigen::AlignedBox3d(hand - Eigen::Vector3d::Constant(0.15),
                                              hand + Eigen::Vector3d::Constant(0.15)),
                          0.5f);
  CostParams params;
  params.interference_weight = 2.0;
  const TrajectoryCost with(f.robot, f.sdf, params, field);
  const TrajectoryCost without = with.WithInterference(nullptr);
  CostWorkspace ws;
  Eigen::Matrix3Xd points(3, f.robot->points().size());
  f.robot->PointsW(fk, points);
  int inside = 0;
  for (Eigen::Index i = 0; i < points.cols(); ++i) inside += field->At(points.col(i)) > 0 ? 1 : 0;
  ASSERT_GT(inside, 5);
  const double difference = with.StateCost(f.scene.start, ws, nullptr, nullptr) -
                            without.StateCost(f.scene.start, ws, nullptr, nullptr);
  EXPECT_NEAR(difference, 2.0 * 0.5 * inside, 1e-9);
  // Weight zero (the naive mode) ignores the field.
  params.interference_weight = 0.0;
  EXPECT_DOUBLE_EQ(with.WithParams(params).StateCost(f.scene.start, ws, nullptr, nullptr),
                   without.StateCost(f.scene.start, ws, nullptr, nullptr));
}

// Weights with only the trajectory-shape terms: smoothness and path length.
CostParams PathTermsOnly(double smoothness, double length) {
  CostParams params;
  params.obstacle_weight = 0.0;
  params.interference_weight = 0.0;
  params.smoothness_weight = smoothness;
  params.length_weight = length;
  return params;
}

TEST(TrajectoryCostTest, SmoothnessIsTheSumOfSquaredFiniteDifferenceAccelerations) {
  const Fixture& f = Table();
  CostParams params = PathTermsOnly(0.5, 0.0);
  const TrajectoryCost cost(f.robot, f.sdf, params);
  const int n = 20;
  const double dt = 0.1;
  // A straight line at constant speed has no acceleration.
  const Eigen::MatrixXd line = Line(f.scene.start, f.scene.goals[0].configuration, n);
  EXPECT_NEAR(cost.Evaluate(line, dt).smoothness, 0.0, 1e-12);
  // q(t) = q0 + a t^2 / 2 has acceleration a exactly under central differences.
  Eigen::VectorXd a(f.robot->dof());
  a << 0.1, -0.2, 0.3, 0.05, -0.4, 0.2, 0.6;
  Eigen::MatrixXd parabola(f.robot->dof(), n);
  for (int t = 0; t < n; ++t) parabola.col(t) = f.scene.start + 0.5 * a * (t * dt) * (t * dt);
  Eigen::VectorXd state(n);
  CostWorkspace ws;
  const CostBreakdown b = cost.Evaluate(parabola, dt, ws, state);
  EXPECT_NEAR(b.smoothness, 0.5 * dt * (n - 2) * a.squaredNorm(), 1e-9);
  EXPECT_EQ(state[0], 0.0);  // no smoothness at the fixed endpoints
  EXPECT_EQ(state[n - 1], 0.0);
  EXPECT_NEAR(state[n / 2], 0.5 * dt * a.squaredNorm(), 1e-9);
}

TEST(TrajectoryCostTest, BreakdownAddsUpAndFlagsCollisions) {
  const Fixture& f = Table();
  auto field = BlockField(
      Eigen::AlignedBox3d(Eigen::Vector3d(-0.5, -1.3, 0.7), Eigen::Vector3d(0.6, -0.6, 1.4)), 0.3f);
  const TrajectoryCost cost(f.robot, f.sdf, CostParams{}, field);
  // Through the table: flex the shoulder lift down from the cup-2 goal.
  Eigen::VectorXd low = f.scene.goals[1].configuration;
  low[1] = 1.2;
  const int n = 32;
  const Eigen::MatrixXd traj = Line(f.scene.goals[1].configuration, low, n);
  Eigen::VectorXd state(n);
  CostWorkspace ws;
  const CostBreakdown b = cost.Evaluate(traj, 0.1, ws, state);
  EXPECT_NEAR(b.total, state.sum(), 1e-9 * b.total);
  EXPECT_NEAR(b.total, b.obstacle + b.smoothness + b.interference + b.length, 1e-12);
  EXPECT_GT(b.length, 0.0);
  EXPECT_GT(b.colliding_waypoints, 0);
  EXPECT_LT(b.colliding_waypoints, n);
  EXPECT_GT(b.max_penetration, 0.0);
  EXPECT_FALSE(b.valid());
  EXPECT_GT(b.obstacle, 0.0);
  EXPECT_GT(b.interference, 0.0);
  EXPECT_EQ(b.out_of_limit_waypoints, 0);
  Eigen::MatrixXd beyond = traj;
  beyond(3, 5) = 0.3;  // elbow flex above its upper limit
  EXPECT_EQ(cost.Evaluate(beyond, 0.1).out_of_limit_waypoints, 1);
}

TEST(TrajectoryCostTest, EvaluationAllocatesNothing) {
  const Fixture& f = Table();
  auto field = BlockField(
      Eigen::AlignedBox3d(Eigen::Vector3d(-0.5, -1.3, 0.7), Eigen::Vector3d(0.6, -0.6, 1.4)), 0.3f);
  const TrajectoryCost cost(f.robot, f.sdf, CostParams{}, field);
  const int n = 64;
  const Eigen::MatrixXd traj = Line(f.scene.start, f.scene.goals[1].configuration, n);
  Eigen::VectorXd state(n);
  CostWorkspace ws;
  RobotStompCost adapter(cost);
  CostBreakdown b;
  bool valid = false;
  long allocations = 0;
  {
    testing::MallocCounter counter;
    Eigen::internal::set_is_malloc_allowed(false);
    b = cost.Evaluate(traj, 0.05, ws, state);
    valid = adapter.Evaluate(traj, 0.05, state);
    valid = adapter.IsValid(traj.col(0)) && valid;
    f.robot->ForwardKinematics(traj.col(3), ws.fk);
    Eigen::internal::set_is_malloc_allowed(true);
    allocations = counter.count();
  }
  if (testing::MallocCounter::supported()) {
    EXPECT_EQ(allocations, 0);
  }
  EXPECT_GT(b.total, 0.0);
  EXPECT_EQ(valid, b.valid());
}

TEST(TrajectoryCostTest, ConcurrentEvaluationWithOwnWorkspacesAgrees) {
  const Fixture& f = Table();
  auto field = BlockField(
      Eigen::AlignedBox3d(Eigen::Vector3d(-0.5, -1.3, 0.7), Eigen::Vector3d(0.6, -0.6, 1.4)), 0.3f);
  const TrajectoryCost cost(f.robot, f.sdf, CostParams{}, field);
  const Eigen::MatrixXd traj = Line(f.scene.start, f.scene.goals[1].configuration, 64);
  const double expected = cost.Evaluate(traj, 0.05).total;
  double results[2] = {0.0, 0.0};
  std::thread workers[2];
  for (int w = 0; w < 2; ++w) {
    workers[w] = std::thread([&, w] {
      CostWorkspace ws;
      Eigen::VectorXd state(traj.cols());
      for (int i = 0; i < 50; ++i) results[w] = cost.Evaluate(traj, 0.05, ws, state).total;
    });
  }
  for (std::thread& t : workers) t.join();
  EXPECT_EQ(results[0], expected);
  EXPECT_EQ(results[1], expected);
}

TEST(TrajectoryCostTest, LengthIsTheWeightedJointSpacePathLengthSplitOverWaypoints) {
  const Fixture& f = Table();
  CostParams params = PathTermsOnly(0.0, 0.2);
  const TrajectoryCost cost(f.robot, f.sdf, params);
  const int n = 21;
  const double dt = 0.1;
  const Eigen::VectorXd& a = f.scene.start;
  const Eigen::VectorXd& b = f.scene.goals[0].configuration;
  Eigen::VectorXd state(n);
  CostWorkspace ws;
  const CostBreakdown line = cost.Evaluate(Line(a, b, n), dt, ws, state);
  EXPECT_NEAR(line.length, 0.2 * (b - a).norm(), 1e-12);
  EXPECT_NEAR(line.total, state.sum(), 1e-12);
  // Half a segment at each end, a whole one (two halves) inside.
  const double segment = 0.2 * (b - a).norm() / (n - 1);
  EXPECT_NEAR(state[0], 0.5 * segment, 1e-12);
  EXPECT_NEAR(state[n - 1], 0.5 * segment, 1e-12);
  EXPECT_NEAR(state[n / 2], segment, 1e-12);
  // A detour through a third configuration costs its extra length, whatever dt is.
  Eigen::VectorXd via = 0.5 * (a + b);
  via[2] += 0.4;
  Eigen::MatrixXd detour(f.robot->dof(), n);
  detour.leftCols(11) = Line(a, via, 11);
  detour.rightCols(11) = Line(via, b, 11);
  const double detour_length = (via - a).norm() + (b - via).norm();
  EXPECT_NEAR(cost.Evaluate(detour, dt).length, 0.2 * detour_length, 1e-12);
  EXPECT_NEAR(cost.Evaluate(detour, 5 * dt).length, 0.2 * detour_length, 1e-12);
  EXPECT_GT(cost.Evaluate(detour, dt).total, line.total);
  // No motion, no length; weight 0, no term.
  EXPECT_EQ(cost.Evaluate(Line(a, a, n), dt).length, 0.0);
  params.length_weight = 0.0;
  EXPECT_EQ(cost.WithParams(params).Evaluate(detour, dt).total, 0.0);
}

TEST(TrajectoryCostTest, RejectsBadShapesAndWeights) {
  const Fixture& f = Table();
  const TrajectoryCost cost(f.robot, f.sdf, CostParams{});
  CostWorkspace ws;
  Eigen::VectorXd state(10);
  EXPECT_THAT(
      [&] { static_cast<void>(cost.Evaluate(Eigen::MatrixXd::Zero(6, 10), 0.1, ws, state)); },
      ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("got 6 x 10")));
  EXPECT_THROW(static_cast<void>(cost.Evaluate(Eigen::MatrixXd::Zero(7, 10), 0.0, ws, state)),
               std::invalid_argument);
  CostParams bad;
  bad.clearance = -0.01;
  EXPECT_THAT([&] { TrajectoryCost c(f.robot, f.sdf, bad); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("clearance")));
  bad = CostParams{};
  bad.obstacle_weight = std::nan("");
  EXPECT_THROW(static_cast<void>(cost.WithParams(bad)), std::invalid_argument);
  bad = CostParams{};
  bad.length_weight = -1.0;
  EXPECT_THAT([&] { static_cast<void>(cost.WithParams(bad)); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("length_weight")));
  EXPECT_THROW(TrajectoryCost(nullptr, f.sdf, CostParams{}), std::invalid_argument);
}

TEST(InterferenceFieldTest, BatchedSumEqualsTheSumOfLookups) {
  auto field = BlockField(
      Eigen::AlignedBox3d(Eigen::Vector3d(-0.5, -1.3, 0.7), Eigen::Vector3d(0.6, -0.6, 1.4)), 0.6f);
  std::mt19937_64 rng(4);
  // Inside, around and well outside the grid (origin (-1, -2, 0), 2.5 x 2.5 x 2 m).
  std::uniform_real_distribution<double> ux(-1.5, 2.0), uy(-2.5, 1.0), uz(-0.5, 2.5);
  const int n = 300;
  std::vector<double> x(n), y(n), z(n);
  double expected = 0.0;
  for (int i = 0; i < n; ++i) {
    x[i] = ux(rng);
    y[i] = uy(rng);
    z[i] = uz(rng);
    if (i == 7) x[i] = std::numeric_limits<double>::quiet_NaN();
    if (i == 8) y[i] = std::numeric_limits<double>::infinity();
    expected += field->At(Eigen::Vector3d(x[i], y[i], z[i]));
  }
  EXPECT_GT(expected, 0.0);
  EXPECT_EQ(field->SumAt(x.data(), y.data(), z.data(), n), expected);
}

TEST(InterferenceFieldTest, ValidatesItsInput) {
  occupancy::GridSpec grid;
  grid.dims = Eigen::Vector3i(4, 4, 4);
  EXPECT_THAT([&] { InterferenceField field(grid, Eigen::VectorXf::Zero(10)); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("10 values")));
  Eigen::VectorXf v = Eigen::VectorXf::Zero(64);
  v[7] = 1.5f;
  EXPECT_THAT([&] { InterferenceField field(grid, v); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("voxel 7")));
  v[7] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(InterferenceField(grid, v), std::invalid_argument);
  v[7] = 0.25f;
  const InterferenceField field(grid, v);
  EXPECT_FLOAT_EQ(field.At(grid.Center(7)), 0.25f);
  EXPECT_FLOAT_EQ(field.At(grid.Center(8)), 0.0f);
  EXPECT_FLOAT_EQ(field.At(Eigen::Vector3d(100, 0, 0)), 0.0f);  // outside the grid
  EXPECT_TRUE(field.support_W().contains(grid.Center(7)));
  EXPECT_DOUBLE_EQ(field.total(), 0.25);
  EXPECT_TRUE(InterferenceField::Zero(grid).support_W().isEmpty());
  // The lookup finds IndexOf's voxel.
  occupancy::GridSpec odd;
  odd.origin = Eigen::Vector3d(-0.731, -1.93, 0.017);
  odd.dims = Eigen::Vector3i(23, 31, 17);
  odd.voxel_size = 0.047;
  Eigen::VectorXf ramp(odd.size());
  for (Eigen::Index i = 0; i < ramp.size(); ++i) ramp[i] = static_cast<float>(i) / ramp.size();
  const InterferenceField ramp_field(odd, ramp);
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  for (int i = 0; i < 20000; ++i) {
    const Eigen::Vector3d p(u(rng), u(rng) - 1.0, u(rng) + 0.5);
    const int64_t index = odd.IndexOf(p);
    EXPECT_EQ(ramp_field.At(p), index < 0 ? 0.0f : ramp[index]) << p.transpose();
  }
  occupancy::GridSpec bad = grid;
  bad.voxel_size = -1.0;
  EXPECT_THROW(static_cast<void>(InterferenceField::Zero(bad)), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::planning

namespace foresight::planning {
namespace {

// A 1 cm plate across the path of the PR2's arm between two waypoints, each of which is clear of
// it: the waypoint-only check misses it, the samples between the waypoints do not.
struct PlateCell {
  std::shared_ptr<const RobotModel> robot =
      std::make_shared<const RobotModel>(foresight::testing::Pr2Model());
  std::shared_ptr<const SignedDistanceField> sdf;
  Eigen::VectorXd a = Eigen::VectorXd::Zero(7);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(7);
  PlateCell() {
    // The arm stretched forward at shoulder height; the pan swings it across y = -0.188, where a
    // plate 0.01 m thick stands from the elbow to the wrist.
    Primitive plate;
    plate.name = "plate";
    plate.type = ShapeType::kBox;
    plate.size = Eigen::Vector3d(0.30, 0.01, 0.30);
    plate.X_WS.translation() = Eigen::Vector3d(0.62, -0.188, 0.79);
    DistanceFieldParams params;
    params.resolution = 0.01;
    sdf = std::make_shared<const SignedDistanceField>(BuildSignedDistanceField(
        {plate}, {},
        Eigen::AlignedBox3d(Eigen::Vector3d(-0.2, -0.9, 0.4), Eigen::Vector3d(1.1, 0.5, 1.2)),
        params));
    a[0] = -0.45;
    b[0] = 0.45;
  }
};

TEST(BetweenWaypointsTest, AThinPlateBetweenTwoClearWaypointsIsCaught) {
  const PlateCell cell;
  CostParams params;
  const TrajectoryCost cost(cell.robot, cell.sdf, params);
  CostWorkspace ws;
  // Both waypoints are clear of the plate: a check at the waypoints alone passes.
  ASSERT_TRUE(cost.IsValid(cell.a, ws));
  ASSERT_TRUE(cost.IsValid(cell.b, ws));
  Eigen::MatrixXd two(7, 2);
  two << cell.a, cell.b;
  const CostBreakdown b = cost.Evaluate(two, 1.0);
  EXPECT_EQ(b.colliding_waypoints, 0);
  EXPECT_EQ(b.colliding_segments, 1);
  EXPECT_FALSE(b.valid());
  EXPECT_GT(b.obstacle, 0.0);
  EXPECT_GT(b.max_penetration, 0.0);
  // The same segment, well clear of the plate, is not sampled and costs nothing.
  Eigen::MatrixXd clear = two;
  clear.row(1).setConstant(0.6);  // shoulder lift: the arm points down, under the plate
  clear(0, 0) = -0.45;
  clear(0, 1) = -0.44;
  ASSERT_TRUE(cost.IsValid(clear.col(0), ws));
  EXPECT_TRUE(cost.Evaluate(clear, 1.0).valid());
  // The final check of a timed trajectory finds it too, and says which sphere, when and where.
  const RobotModel& robot = *cell.robot;
  const TimingResult timed = TimeParameterize(Line(cell.a, cell.b, 16), Eigen::VectorXd::Zero(7),
                                              2.0, robot.lower_limits(), robot.upper_limits(),
                                              robot.velocity_limits(), robot.acceleration_limits());
  ASSERT_TRUE(timed.within_limits);
  const TrajectoryCheck check = cost.CheckTrajectory(timed.trajectory, ws);
  EXPECT_FALSE(check.valid);
  EXPECT_THAT(check.reason, HasSubstr("penetrates a static obstacle"));
  EXPECT_THAT(check.reason, HasSubstr("of link 'r_"));
  EXPECT_GT(check.time, 0.0);
  EXPECT_LT(check.time, timed.trajectory.duration());
  EXPECT_GT(check.penetration, 0.0);
  // Samples between points are no farther apart than the stated step: the check looked at many
  // more configurations than the 16 points.
  EXPECT_GT(check.samples, 16);
}

TEST(BetweenWaypointsTest, RolloutsCheckedAlongTheChordsSeeThePlateToo) {
  // STOMP's rollouts are costed along the straight lines their spheres take between waypoints,
  // without forward kinematics: the plate across the swing costs and counts there too.
  const PlateCell cell;
  const TrajectoryCost cost(cell.robot, cell.sdf, CostParams{});
  CostWorkspace ws;
  Eigen::MatrixXd two(7, 2);
  two << cell.a, cell.b;
  Eigen::VectorXd state(2);
  const CostBreakdown chords = cost.Evaluate(two, 1.0, ws, state, SegmentCheck::kChords);
  EXPECT_EQ(chords.colliding_waypoints, 0);
  EXPECT_EQ(chords.colliding_segments, 1);
  EXPECT_GT(chords.obstacle, 0.0);
  EXPECT_NEAR(state.sum(), chords.total, 1e-9 * std::max(1.0, chords.total));
  // Clear of the plate, the chords cost what the exact samples do: nothing.
  Eigen::MatrixXd clear = two;
  clear.row(1).setConstant(0.6);
  clear(0, 0) = -0.45;
  clear(0, 1) = -0.44;
  const CostBreakdown free = cost.Evaluate(clear, 1.0, ws, state, SegmentCheck::kChords);
  EXPECT_EQ(free.colliding_segments, 0);
  EXPECT_DOUBLE_EQ(free.obstacle, cost.Evaluate(clear, 1.0).obstacle);
  // Through the adapter STOMP uses: its rollouts are costed along the chords, its candidates
  // (Evaluate) sampled; both see the plate.
  RobotStompCost adapter(cost);
  adapter.EvaluateRollout(two, 1.0, state);
  EXPECT_GT(state.sum(), 0.0);
  EXPECT_EQ(adapter.last_breakdown().colliding_segments, 1);
  EXPECT_FALSE(adapter.Evaluate(two, 1.0, state));
  EXPECT_EQ(adapter.last_breakdown().colliding_segments, 1);
}

TEST(BetweenWaypointsTest, AClearPlanPassesAndTheStepIsValidated) {
  const PlateCell cell;
  const RobotModel& robot = *cell.robot;
  CostParams params;
  const TrajectoryCost cost(cell.robot, cell.sdf, params);
  // The same swing with the arm lowered under the plate.
  Eigen::VectorXd a = cell.a;
  Eigen::VectorXd b = cell.b;
  a[1] = b[1] = 0.8;
  const TimingResult timed =
      TimeParameterize(Line(a, b, 8), Eigen::VectorXd::Zero(7), 1.5, robot.lower_limits(),
                       robot.upper_limits(), robot.velocity_limits(), robot.acceleration_limits());
  CostWorkspace ws;
  const TrajectoryCheck check = cost.CheckTrajectory(timed.trajectory, ws);
  EXPECT_TRUE(check.valid) << check.reason;
  EXPECT_TRUE(check.reason.empty());
  EXPECT_GT(check.samples, 8);
  // A coarser step takes fewer samples.
  CostParams coarse = params;
  coarse.max_sphere_step = 0.1;
  const TrajectoryCheck fewer =
      TrajectoryCost(cell.robot, cell.sdf, coarse).CheckTrajectory(timed.trajectory, ws);
  EXPECT_LT(fewer.samples, check.samples);
  CostParams bad = params;
  bad.max_sphere_step = 0.0;
  EXPECT_THROW((void)TrajectoryCost(cell.robot, cell.sdf, bad), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::planning
