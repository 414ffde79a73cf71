#include "core/planning/replanner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "core/common/clock.h"
#include "core/common/demand.h"
#include "core/common/hash.h"
#include "core/planning/robot_stomp_cost.h"

namespace foresight::planning {
namespace {

// The noise seed of task k at tick i: independent of which thread runs it.
uint64_t TaskSeed(uint64_t base, int tick, int task) {
  using common::SplitMix64;
  return SplitMix64(SplitMix64(base ^ static_cast<uint64_t>(tick)) + static_cast<uint64_t>(task));
}

// Shortest nominal duration of a plan that moves, s: below it the path left is a few
// micro-radians long and the robot plans one tick of holding the goal instead.
constexpr double kMinPlanDuration = 1e-3;

// Joint speed below which a robot counts as at rest, rad/s or m/s.
constexpr double kRestSpeed = 1e-9;

[[noreturn]] void Invalid(const std::string& what) {
  throw std::invalid_argument("MultiTaskReplanner: " + what);
}

}  // namespace

std::string TaskPlan::invalid_reason() const {
  if (!result.valid) return std::string("no valid plan (") + ToString(result.status) + ")";
  if (!breakdown.valid()) {
    std::ostringstream msg;
    msg << "the plan collides at " << breakdown.colliding_waypoints << " waypoints and "
        << breakdown.colliding_segments << " segments between them, or leaves the joint limits at "
        << breakdown.out_of_limit_waypoints << " waypoints";
    return msg.str();
  }
  if (!timing.within_limits) {
    return "no timing within the joint limits (" + timing.limiting + " of joint " +
           std::to_string(timing.limiting_joint) + ")";
  }
  if (!check.valid) return "the timed trajectory fails the final check: " + check.reason;
  return {};
}

const char* ToString(InterferenceMode mode) {
  switch (mode) {
    case InterferenceMode::kNaive:
      return "naive";
    case InterferenceMode::kCurrent:
      return "current";
    case InterferenceMode::kPredicted:
      return "predicted";
  }
  return "unknown";
}

double PathLength(const Eigen::Ref<const Eigen::MatrixXd>& path) {
  double length = 0.0;
  for (Eigen::Index t = 1; t < path.cols(); ++t) length += (path.col(t) - path.col(t - 1)).norm();
  return length;
}

Eigen::MatrixXd ResampleByArcLength(const Eigen::Ref<const Eigen::MatrixXd>& path, int waypoints) {
  if (path.cols() < 1 || path.rows() < 1 || waypoints < 2) {
    std::ostringstream msg;
    msg << "ResampleByArcLength: need a non-empty path and >= 2 waypoints, got a " << path.rows()
        << " x " << path.cols() << " path and " << waypoints << " waypoints";
    throw std::invalid_argument(msg.str());
  }
  const Eigen::Index m = path.cols();
  Eigen::MatrixXd out(path.rows(), waypoints);
  const double total = PathLength(path);
  if (!(total > 1e-12)) {
    // No length to spread over: a straight line between the (nearly equal) ends.
    for (int t = 0; t < waypoints; ++t) {
      const double s = static_cast<double>(t) / (waypoints - 1);
      out.col(t) = path.col(0) + s * (path.col(m - 1) - path.col(0));
    }
  } else {
    Eigen::Index segment = 0;
    double walked = 0.0;  // arc length at the start of `segment`
    for (int t = 0; t < waypoints; ++t) {
      const double target = total * t / (waypoints - 1);
      double length = (path.col(segment + 1) - path.col(segment)).norm();
      while (segment + 2 < m && walked + length < target) {
        walked += length;
        ++segment;
        length = (path.col(segment + 1) - path.col(segment)).norm();
      }
      const double u = length > 0.0 ? std::clamp((target - walked) / length, 0.0, 1.0) : 0.0;
      out.col(t) = path.col(segment) + u * (path.col(segment + 1) - path.col(segment));
    }
  }
  out.col(0) = path.col(0);
  out.col(waypoints - 1) = path.col(m - 1);
  return out;
}

Eigen::MatrixXd ReconnectPrevious(const Eigen::Ref<const Eigen::MatrixXd>& previous,
                                  const Eigen::Ref<const Eigen::VectorXd>& current, int waypoints) {
  if (previous.cols() < 1 || previous.rows() != current.size()) {
    std::ostringstream msg;
    msg << "ReconnectPrevious: a " << previous.rows() << " x " << previous.cols()
        << " previous plan and a configuration of size " << current.size();
    throw std::invalid_argument(msg.str());
  }
  const Eigen::Index m = previous.cols();
  // The closest point of the previous polyline to `current`.
  Eigen::Index best_segment = 0;
  double best_distance = std::numeric_limits<double>::infinity();
  for (Eigen::Index s = 0; s + 1 < m; ++s) {
    const Eigen::VectorXd ab = previous.col(s + 1) - previous.col(s);
    const double l2 = ab.squaredNorm();
    const double u =
        l2 > 0.0 ? std::clamp((current - previous.col(s)).dot(ab) / l2, 0.0, 1.0) : 0.0;
    const double d = (previous.col(s) + u * ab - current).norm();
    // Ties go to the later segment: a robot at its goal reconnects to the goal's end of a plan
    // that loops back through the goal, not to its start (which would replay the loop).
    if (d <= best_distance) {
      best_distance = d;
      best_segment = s;
    }
  }
  // current, then the previous plan after that point, up to its goal.
  const Eigen::Index rest = m >= 2 ? m - 1 - best_segment : 0;
  Eigen::MatrixXd path(previous.rows(), rest + 1);
  path.col(0) = current;
  if (rest > 0) path.rightCols(rest) = previous.rightCols(rest);
  if (m == 1) {
    path.resize(previous.rows(), 2);
    path.col(0) = current;
    path.col(1) = previous.col(0);
  }
  return ResampleByArcLength(path, waypoints);
}

MultiTaskReplanner::MultiTaskReplanner(const TrajectoryCost& cost, std::vector<ReplannerTask> tasks,
                                       const Eigen::Ref<const Eigen::VectorXd>& start,
                                       const ReplannerParams& params, BatchRunner runner)
    : cost_(cost.WithParams(params.cost)),
      params_(params),
      stomp_(WithRobotNoise(params.stomp, cost.robot()), cost.robot().lower_limits(),
             cost.robot().upper_limits()),
      pool_(runner ? 1 : std::max(1, params.threads)),
      runner_(std::move(runner)) {
  std::ostringstream msg;
  if (!(params.tick_duration > 0.0 && std::isfinite(params.tick_duration))) {
    msg << "tick_duration must be positive and finite, got " << params.tick_duration << " s";
    Invalid(msg.str());
  }
  if (params.threads < 1) {
    msg << "threads must be >= 1, got " << params.threads;
    Invalid(msg.str());
  }
  if (!(params.goal_tolerance >= 0.0 && std::isfinite(params.goal_tolerance))) {
    msg << "goal_tolerance must be finite and >= 0, got " << params.goal_tolerance;
    Invalid(msg.str());
  }
  if (!(params.timing.velocity_scale > 0.0 && params.timing.velocity_scale <= 1.0 &&
        params.timing.acceleration_scale > 0.0 && params.timing.acceleration_scale <= 1.0)) {
    msg << "velocity_scale and acceleration_scale must be in (0, 1], got "
        << params.timing.velocity_scale << " and " << params.timing.acceleration_scale;
    Invalid(msg.str());
  }
  if (tasks.empty()) Invalid("no tasks");
  const RobotModel& robot = cost.robot();
  if (const std::string why = robot.DescribeLimitViolation(start); !why.empty()) {
    Invalid("start configuration: " + why);
  }
  current_ = start;
  current_velocity_ = Eigen::VectorXd::Zero(start.size());
  std::set<std::string> names;
  for (ReplannerTask& task : tasks) {
    if (task.name.empty() || !names.insert(task.name).second) {
      Invalid("task names must be non-empty and unique, got '" + task.name + "'");
    }
    if (const std::string why = robot.DescribeLimitViolation(task.goal); !why.empty()) {
      Invalid("goal of task '" + task.name + "': " + why);
    }
    TaskState state;
    // Continuous joints take the short way round from the start.
    task.goal = robot.UnwrapNear(task.goal, start);
    state.task = std::move(task);
    state.plan = stomp_.StraightLine(start, state.task.goal);
    state.reference_length = PathLength(state.plan);
    state.state_costs.resize(params.stomp.waypoints);
    states_.push_back(std::move(state));
  }
}

void MultiTaskReplanner::SetConfiguration(const Eigen::Ref<const Eigen::VectorXd>& configuration,
                                          const Eigen::Ref<const Eigen::VectorXd>& velocity) {
  if (const std::string why = cost_.robot().DescribeLimitViolation(configuration); !why.empty()) {
    Invalid("robot configuration: " + why);
  }
  if (velocity.size() != 0 && (velocity.size() != configuration.size() || !velocity.allFinite())) {
    std::ostringstream msg;
    msg << "robot velocity: expected " << configuration.size() << " finite values, got "
        << velocity.size();
    Invalid(msg.str());
  }
  current_ = configuration;
  current_velocity_ = velocity.size() == 0 ? Eigen::VectorXd::Zero(configuration.size())
                                           : Eigen::VectorXd(velocity);
  // The measured state replaces the simulated one: nothing is being executed any more.
  executing_ = TimedTrajectory();
  executing_time_ = 0.0;
  executing_task_ = -1;
}

TickResult MultiTaskReplanner::Tick(std::shared_ptr<const InterferenceField> field,
                                    const Termination& termination,
                                    std::optional<double> execute_seconds) {
  if (execute_seconds && !(*execute_seconds >= 0.0 && std::isfinite(*execute_seconds))) {
    std::ostringstream msg;
    msg << "execute_seconds must be finite and >= 0, got " << *execute_seconds;
    Invalid(msg.str());
  }
  const auto tick_start = std::chrono::steady_clock::now();
  const bool naive = params_.mode == InterferenceMode::kNaive;
  CostParams weights = params_.cost;
  if (naive) weights.interference_weight = 0.0;
  const TrajectoryCost tick_cost =
      cost_.WithParams(weights).WithInterference(naive ? nullptr : std::move(field));

  const int k_tasks = num_tasks();
  const int n = params_.stomp.waypoints;
  const double nominal = params_.stomp.duration;
  const double tau = params_.tick_duration;
  const double executed = execute_seconds.value_or(tau);
  TickResult out;
  out.tick = tick_;
  out.mode = params_.mode;
  out.start = current_;
  out.start_velocity = current_velocity_;
  out.tasks.resize(static_cast<size_t>(k_tasks));

  // reconnectPrevious, and a duration that keeps the nominal speed along what is left. It is not
  // raised to a tick: on the last approach the robot arrives within the tick, and asking a robot
  // in motion to take longer over a path shorter than it needs to stop makes it overshoot the
  // goal and come back (the time parameterisation lengthens a duration the limits cannot meet,
  // never shortens one). Only a robot already at the goal plans a tick of holding it.
  std::vector<Eigen::MatrixXd> seeds(static_cast<size_t>(k_tasks));
  std::vector<double> durations(static_cast<size_t>(k_tasks));
  for (int k = 0; k < k_tasks; ++k) {
    const TaskState& s = states_[static_cast<size_t>(k)];
    seeds[k] = ReconnectPrevious(s.plan, current_, n);
    const double length = PathLength(seeds[k]);
    const double scaled = s.reference_length > 1e-12 ? nominal * length / s.reference_length : 0.0;
    durations[k] = scaled > kMinPlanDuration ? std::min(scaled, std::max(nominal, tau)) : tau;
  }

  const std::function<void(int)> plan_task = [&](int k) {
    const auto task_start = std::chrono::steady_clock::now();
    TaskState& s = states_[static_cast<size_t>(k)];
    TaskPlan& plan = out.tasks[static_cast<size_t>(k)];
    RobotStompCost adapter(tick_cost);
    SolveOptions options;
    options.rng_seed = TaskSeed(params_.seed, tick_, k);
    options.duration = durations[k];
    plan.name = s.task.name;
    plan.duration = durations[k];
    plan.result = stomp_.Solve(seeds[k], adapter, termination, s.ws, options);
    // A robot at rest at this task's goal holds it (a timed detour away and back would take it
    // off the goal for longer than a tick): the seed, every waypoint at the goal, replaces the
    // plan when it is valid.
    const bool at_goal = (current_ - s.task.goal).norm() <= params_.goal_tolerance &&
                         current_velocity_.cwiseAbs().maxCoeff() <= kRestSpeed;
    if (at_goal && plan.result.seed_valid) {
      plan.result.trajectory = seeds[k];
      plan.result.cost = plan.result.seed_cost;
      plan.result.valid = true;
      plan.result.status = StompStatus::kSolved;
      plan.result.best_iteration = -1;
    }
    plan.breakdown =
        tick_cost.Evaluate(plan.result.trajectory, plan.result.dt, s.cost_ws, s.state_costs);
    // The executable trajectory: the waypoints timed within the limits from the robot's velocity,
    // then checked between its points.
    if (plan.result.trajectory.allFinite()) {
      const RobotModel& robot = tick_cost.robot();
      plan.timing =
          TimeParameterize(plan.result.trajectory, current_velocity_, durations[k],
                           robot.lower_limits(), robot.upper_limits(), robot.velocity_limits(),
                           robot.acceleration_limits(), params_.timing);
      plan.trajectory = plan.timing.trajectory;
      plan.check = tick_cost.CheckTrajectory(plan.trajectory, s.cost_ws);
    } else {
      plan.timing.within_limits = false;
      plan.check.valid = false;
      plan.check.reason = "the plan is not finite";
    }
    plan.seconds = common::SecondsSince(task_start);
  };
  if (runner_) {
    runner_(k_tasks, plan_task);
  } else {
    pool_.Run(k_tasks, plan_task);
  }

  // The task being executed keeps its trajectory when its new plan cannot be timed from the
  // robot's state (a robot too fast to stop on a shorter path): what it executes is known to be
  // within the limits and clear of the static obstacles.
  if (executing_task_ >= 0 && !executing_.empty()) {
    TaskPlan& plan = out.tasks[static_cast<size_t>(executing_task_)];
    if (plan.result.valid && plan.breakdown.valid() && !plan.executable()) {
      plan.trajectory = executing_.Remainder(executing_time_);
      plan.timing.within_limits = true;
      plan.timing.limiting = "continued";
      plan.timing.stretch = 1.0;
      plan.check = TrajectoryCheck{};
    }
  }

  // The least-cost executable task wins (ties: the lower index).
  for (int k = 0; k < k_tasks; ++k) {
    const TaskPlan& plan = out.tasks[static_cast<size_t>(k)];
    if (!plan.executable()) continue;
    if (out.best_task < 0 ||
        plan.breakdown.total < out.tasks[static_cast<size_t>(out.best_task)].breakdown.total) {
      out.best_task = k;
    }
  }
  for (int k = 0; k < k_tasks; ++k) {
    states_[static_cast<size_t>(k)].plan = out.tasks[static_cast<size_t>(k)].result.trajectory;
  }

  // Simulated execution of the tick: the winner from its start; with no executable plan, the
  // trajectory being executed goes on (a robot cannot stop at once), and with none the robot
  // stays at rest.
  if (out.best_task >= 0) {
    executing_ = out.tasks[static_cast<size_t>(out.best_task)].trajectory;
    executing_time_ = 0.0;
    executing_task_ = out.best_task;
  }
  if (!executing_.empty()) {
    executing_time_ += executed;
    out.executed_to.resize(current_.size());
    executing_.Sample(executing_time_, out.executed_to, &out.executed_velocity);
    const Eigen::VectorXd& goal = states_[static_cast<size_t>(executing_task_)].task.goal;
    out.goal_reached = executing_time_ >= executing_.duration() &&
                       (out.executed_to - goal).norm() <= params_.goal_tolerance;
  } else {
    out.executed_to = current_;
    out.executed_velocity = current_velocity_;
  }
  current_ = out.executed_to;
  current_velocity_ = out.executed_velocity;

  std::ostringstream msg;
  msg << "tick " << tick_ << " (" << ToString(params_.mode) << "): ";
  if (out.best_task >= 0) {
    msg << "executing '" << out.tasks[static_cast<size_t>(out.best_task)].name << "'";
  } else if (!executing_.empty()) {
    msg << "no executable plan, going on with the previous one";
  } else {
    msg << "no executable plan, holding";
  }
  for (const TaskPlan& plan : out.tasks) {
    msg << "; " << plan.name << " " << ToString(plan.result.status) << " cost "
        << plan.breakdown.total;
    if (plan.result.valid && !plan.executable()) msg << " (" << plan.invalid_reason() << ")";
  }
  out.message = msg.str();
  ++tick_;
  out.seconds = common::SecondsSince(tick_start);
  return out;
}

}  // namespace foresight::planning
