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

[[noreturn]] void Invalid(const std::string& what) {
  throw std::invalid_argument("MultiTaskReplanner: " + what);
}

}  // namespace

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

Eigen::VectorXd ConfigurationAt(const Eigen::Ref<const Eigen::MatrixXd>& trajectory, double dt,
                                double time) {
  FORESIGHT_DEMAND(trajectory.cols() >= 1 && dt > 0.0);
  const Eigen::Index last = trajectory.cols() - 1;
  const double u = time / dt;
  if (!(u < static_cast<double>(last))) return trajectory.col(last);
  if (!(u > 0.0)) return trajectory.col(0);
  const Eigen::Index i = static_cast<Eigen::Index>(u);
  const double f = u - static_cast<double>(i);
  return trajectory.col(i) + f * (trajectory.col(i + 1) - trajectory.col(i));
}

MultiTaskReplanner::MultiTaskReplanner(const TrajectoryCost& cost, std::vector<ReplannerTask> tasks,
                                       const Eigen::Ref<const Eigen::VectorXd>& start,
                                       const ReplannerParams& params, BatchRunner runner)
    : cost_(cost.WithParams(params.cost)),
      params_(params),
      stomp_(params.stomp, cost.robot().lower_limits(), cost.robot().upper_limits()),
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
  if (tasks.empty()) Invalid("no tasks");
  const RobotModel& robot = cost.robot();
  if (const std::string why = robot.DescribeLimitViolation(start); !why.empty()) {
    Invalid("start configuration: " + why);
  }
  current_ = start;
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

void MultiTaskReplanner::SetConfiguration(const Eigen::Ref<const Eigen::VectorXd>& configuration) {
  if (const std::string why = cost_.robot().DescribeLimitViolation(configuration); !why.empty()) {
    Invalid("robot configuration: " + why);
  }
  current_ = configuration;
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
  out.tasks.resize(static_cast<size_t>(k_tasks));

  // reconnectPrevious, and a duration that keeps the nominal speed along what is left.
  std::vector<Eigen::MatrixXd> seeds(static_cast<size_t>(k_tasks));
  std::vector<double> durations(static_cast<size_t>(k_tasks));
  for (int k = 0; k < k_tasks; ++k) {
    const TaskState& s = states_[static_cast<size_t>(k)];
    seeds[k] = ReconnectPrevious(s.plan, current_, n);
    const double length = PathLength(seeds[k]);
    const double scaled = s.reference_length > 1e-12 ? nominal * length / s.reference_length : 0.0;
    durations[k] = std::clamp(scaled, tau, std::max(nominal, tau));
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
    plan.breakdown =
        tick_cost.Evaluate(plan.result.trajectory, plan.result.dt, s.cost_ws, s.state_costs);
    plan.seconds = common::SecondsSince(task_start);
  };
  if (runner_) {
    runner_(k_tasks, plan_task);
  } else {
    pool_.Run(k_tasks, plan_task);
  }

  // The least-cost valid task wins (ties: the lower index).
  for (int k = 0; k < k_tasks; ++k) {
    const TaskPlan& plan = out.tasks[static_cast<size_t>(k)];
    if (!plan.result.valid || !plan.breakdown.valid()) continue;
    if (out.best_task < 0 ||
        plan.breakdown.total < out.tasks[static_cast<size_t>(out.best_task)].breakdown.total) {
      out.best_task = k;
    }
  }
  for (int k = 0; k < k_tasks; ++k) {
    states_[static_cast<size_t>(k)].plan = out.tasks[static_cast<size_t>(k)].result.trajectory;
  }

  // Simulated execution of one tick of the winner; with no valid plan the robot holds still.
  if (out.best_task >= 0) {
    const TaskPlan& best = out.tasks[static_cast<size_t>(out.best_task)];
    const Eigen::MatrixXd& traj = best.result.trajectory;
    out.executed_to = executed >= best.duration ? Eigen::VectorXd(traj.col(n - 1))
                                                : ConfigurationAt(traj, best.result.dt, executed);
    const Eigen::VectorXd& goal = states_[static_cast<size_t>(out.best_task)].task.goal;
    out.goal_reached = (out.executed_to - goal).norm() <= params_.goal_tolerance;
  } else {
    out.executed_to = current_;
  }
  current_ = out.executed_to;

  std::ostringstream msg;
  msg << "tick " << tick_ << " (" << ToString(params_.mode) << "): ";
  if (out.best_task >= 0) {
    msg << "executing '" << out.tasks[static_cast<size_t>(out.best_task)].name << "'";
  } else {
    msg << "no valid plan, holding";
  }
  for (const TaskPlan& plan : out.tasks) {
    msg << "; " << plan.name << " " << ToString(plan.result.status) << " cost "
        << plan.breakdown.total;
  }
  out.message = msg.str();
  ++tick_;
  out.seconds = common::SecondsSince(tick_start);
  return out;
}

}  // namespace foresight::planning
