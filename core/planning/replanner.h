#pragma once

#include <Eigen/Core>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/planning/interference_field.h"
#include "core/planning/stomp.h"
#include "core/planning/thread_pool.h"
#include "core/planning/time_parameterization.h"
#include "core/planning/trajectory_cost.h"

namespace foresight::planning {

// Which human field the planner is told about (Mainprice & Berenson 2013, V-B). The mode only
// decides whether the interference term is used; the caller passes the matching field (the
// occupancy seen now, or the predicted occupancy) to Tick.
enum class InterferenceMode {
  kNaive,      // ignore the human: interference weight 0, the field is not looked at
  kCurrent,    // the field is the currently observed occupancy
  kPredicted,  // the field is the predicted occupancy p(x | partial motion)
};
[[nodiscard]] const char* ToString(InterferenceMode mode);

struct ReplannerParams {
  StompParams stomp;  // per-task STOMP; stomp.duration is the nominal time for the first plan, s
  CostParams cost;    // cost weights (the interference weight is ignored in kNaive mode)
  // Scaling of the joint velocity and acceleration limits every plan is timed within.
  TimingParams timing;
  InterferenceMode mode = InterferenceMode::kPredicted;
  double tick_duration = 0.25;   // robot motion executed per tick, s (> 0)
  int threads = 2;               // threads running the K STOMPs, the caller's included (>= 1)
  uint64_t seed = 1;             // base noise seed; task k at tick i uses a seed mixed from both
  double goal_tolerance = 1e-6;  // joint distance at which the executed task's goal is reached, rad
};

// One robot task: reach a joint-space goal.
struct ReplannerTask {
  std::string name;
  Eigen::VectorXd goal;  // one value per robot joint, rad or m, within limits
};

// What one task's STOMP produced at a tick, and the executable trajectory made of it.
struct TaskPlan {
  std::string name;
  StompResult result;       // status, waypoints (rows = joints, cols = waypoints), cost, ...
  CostBreakdown breakdown;  // terms of the cost of result.trajectory
  double duration = 0.0;    // nominal time from the tick's start to the goal STOMP costed, s
  // The waypoints timed within the joint limits (TimeParameterize), starting with the robot's
  // velocity at the tick: times from the tick's start. Empty when STOMP returned no waypoints.
  TimedTrajectory trajectory;
  TimingResult timing;    // its stretch and the limit that set its duration
  TrajectoryCheck check;  // the final validity check of `trajectory` between its points
  double seconds = 0.0;   // wall-clock time of this STOMP (informational)
  // A valid STOMP plan, valid at and between its waypoints, timed within every limit and clear
  // of the static obstacles along the timed trajectory: the robot may execute it.
  [[nodiscard]] bool executable() const {
    return result.valid && breakdown.valid() && timing.within_limits && check.valid;
  }
  // Why it is not executable ("" when it is).
  [[nodiscard]] std::string invalid_reason() const;
};

struct TickResult {
  int tick = 0;  // 0-based
  InterferenceMode mode = InterferenceMode::kPredicted;
  Eigen::VectorXd start;           // configuration the tick planned from (the robot's)
  Eigen::VectorXd start_velocity;  // the robot's velocity then: every plan starts with it
  std::vector<TaskPlan> tasks;     // in task order
  // Least-cost task with an executable plan; -1: none, and the robot goes on along the
  // trajectory it was executing (at rest where it has none).
  int best_task = -1;
  Eigen::VectorXd executed_to;        // configuration after executing the tick
  Eigen::VectorXd executed_velocity;  // and the velocity there
  bool goal_reached = false;          // executed_to is the winner's goal, at rest
  double seconds = 0.0;               // wall-clock time of the whole tick (informational)
  std::string message;
};

// Algorithm 1 of the paper: K tasks (goal configurations), each task planned from the robot's
// configuration every tick by its own STOMP warm-started from its previous plan
// (ReconnectPrevious), the K STOMPs running in parallel; the least-cost task wins and one tick of
// its trajectory is executed (simulated). Deterministic for params.seed, whatever the thread
// scheduling. Not thread-safe: call Tick from one thread.
class MultiTaskReplanner {
 public:
  // cost: the static scene and robot (its interference field, if any, is replaced every tick).
  // runner: where the K STOMPs of a tick run; empty = a pool of params.threads owned by this
  // replanner. The result does not depend on it.
  // Throws std::invalid_argument for no tasks, duplicate names, a goal or start of the wrong
  // size, non-finite or out of limits, or invalid params.
  MultiTaskReplanner(const TrajectoryCost& cost, std::vector<ReplannerTask> tasks,
                     const Eigen::Ref<const Eigen::VectorXd>& start, const ReplannerParams& params,
                     BatchRunner runner = {});

  // One tick: plans every task against `field` (null = no human; ignored in kNaive mode) and
  // executes `execute_seconds` of the winner (simulated; unset = params.tick_duration, 0 = the
  // robot does not move, e.g. when its measured state is reported with SetConfiguration).
  // termination bounds every task's STOMP. Throws std::invalid_argument for a negative or
  // non-finite execute_seconds.
  [[nodiscard]] TickResult Tick(std::shared_ptr<const InterferenceField> field,
                                const Termination& termination = {},
                                std::optional<double> execute_seconds = std::nullopt);

  // Moves the robot to a measured configuration (one value per joint) and velocity (empty = at
  // rest): the next tick plans from them. Throws std::invalid_argument, leaving the state
  // unchanged, for a wrong size, non-finite values or a configuration outside the joint limits.
  void SetConfiguration(const Eigen::Ref<const Eigen::VectorXd>& configuration,
                        const Eigen::Ref<const Eigen::VectorXd>& velocity = Eigen::VectorXd());

  [[nodiscard]] const Eigen::VectorXd& configuration() const { return current_; }
  [[nodiscard]] const Eigen::VectorXd& velocity() const { return current_velocity_; }
  // The trajectory the robot is executing (the last winner's, times from the tick it won) and
  // how far along it is, s; empty before the first winner or after SetConfiguration.
  [[nodiscard]] const TimedTrajectory& executing() const { return executing_; }
  [[nodiscard]] double executing_time() const { return executing_time_; }
  [[nodiscard]] int tick() const { return tick_; }
  [[nodiscard]] int num_tasks() const { return static_cast<int>(states_.size()); }
  [[nodiscard]] const ReplannerTask& task(int k) const { return states_.at(k).task; }
  // The task's most recent plan (rows = joints, cols = waypoints); before the first tick the
  // straight line from the start to its goal.
  [[nodiscard]] const Eigen::MatrixXd& plan(int k) const { return states_.at(k).plan; }
  [[nodiscard]] const ReplannerParams& params() const { return params_; }

 private:
  struct TaskState {
    ReplannerTask task;
    Eigen::MatrixXd plan;
    double reference_length = 0.0;  // joint-space length of the first straight line, rad
    StompWorkspace ws;
    CostWorkspace cost_ws;
    Eigen::VectorXd state_costs;
  };

  TrajectoryCost cost_;
  ReplannerParams params_;
  Stomp stomp_;
  std::vector<TaskState> states_;
  Eigen::VectorXd current_;
  Eigen::VectorXd current_velocity_;
  TimedTrajectory executing_;
  double executing_time_ = 0.0;
  int executing_task_ = -1;
  int tick_ = 0;
  ThreadPool pool_;
  BatchRunner runner_;  // empty: pool_
};

// Joint-space length of the polyline through the columns of `path`, rad.
[[nodiscard]] double PathLength(const Eigen::Ref<const Eigen::MatrixXd>& path);

// `waypoints` columns evenly spaced by arc length along the polyline through the columns of
// `path` (rows = joints); the first and last columns are path's first and last, bit for bit.
// Throws std::invalid_argument for an empty path or waypoints < 2.
[[nodiscard]] Eigen::MatrixXd ResampleByArcLength(const Eigen::Ref<const Eigen::MatrixXd>& path,
                                                  int waypoints);

// reconnectPrevious: re-attaches `previous` (rows = joints, cols = waypoints) to `current`:
// finds the point of the previous polyline closest to `current`, keeps the rest of it up to the
// goal, prepends `current` and resamples to `waypoints` columns. Column 0 is `current` and the
// last column the previous goal, bit for bit. Throws std::invalid_argument on size mismatch.
[[nodiscard]] Eigen::MatrixXd ReconnectPrevious(const Eigen::Ref<const Eigen::MatrixXd>& previous,
                                                const Eigen::Ref<const Eigen::VectorXd>& current,
                                                int waypoints);

}  // namespace foresight::planning
