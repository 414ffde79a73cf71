#pragma once

#include <Eigen/Core>
#include <atomic>
#include <chrono>
#include <climits>
#include <cstdint>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "core/planning/normal_sampler.h"

namespace foresight::planning {

// STOMP (Kalakrishnan et al., ICRA 2011) as reference/stomp.md section 6 recommends: noise from
// N(0, R^-1) with R from the padded 5-point acceleration stencil (max-normalised), per-timestep
// exponentiated-cost probabilities, the M-smoothed update with pinned start and goal, clamped
// joint limits, re-costed reused rollouts, the mean as a zero-noise rollout, and the best valid
// trajectory kept.
// Noise standard deviation of every joint when StompParams::stddev is empty and no robot gives
// one, rad.
inline constexpr double kDefaultStddev = 0.3;

struct StompParams {
  // N, including the fixed start (column 0) and goal (column N-1); >= 7. 32 over the default
  // 4 s is one waypoint every 0.13 s: a replanning tick (0.25 s) spans about two, and the cost
  // of a STOMP iteration is proportional to N.
  int waypoints = 32;
  int rollouts = 10;        // new noisy rollouts per iteration; >= 1
  int reused_rollouts = 5;  // best rollouts of the previous iteration kept; >= 0
  int iterations = 50;      // iteration cap; >= 0
  double h = 10.0;          // exponentiated-cost sensitivity; > 0
  // Noise standard deviation per joint (size = DoF, or empty), rad or m: roughly the peak
  // mid-trajectory perturbation. Empty: the robot's own (RobotModel::noise_stddev, from its
  // description) where the planner knows the robot, else kDefaultStddev for every joint.
  std::vector<double> stddev;
  double stddev_decay = 1.0;  // noise multiplier applied per iteration, in (0, 1]
  double duration = 4.0;      // time from start to goal, s (> 0); dt = duration / (N - 1)
  // Stop early once valid and the relative change of the mean's cost stayed below this for
  // convergence_iterations iterations in a row; 0 disables.
  double convergence_tolerance = 0.0;
  int convergence_iterations = 5;  // >= 1
  // Re-evaluate the kept rollouts every iteration (required when the cost can change between
  // iterations; with a fixed cost the result is identical either way). A cost that declares
  // itself stationary (StompCost::IsStationary) is not re-evaluated: its costs cannot change.
  bool recost_reused = true;
  uint64_t seed = 1;  // std::mt19937_64 seed for the noise
};

// Outcome of a Stomp::Solve.
enum class StompStatus {
  kSolved,        // a valid (collision-free, within limits) trajectory is returned
  kInfeasible,    // iterations exhausted without a valid trajectory; the least-cost one is returned
  kCancelled,     // the cancel flag was raised; the best of the completed iterations is returned
  kOutOfTime,     // the deadline passed; the best of the completed iterations is returned
  kInvalidInput,  // NaN, or start/goal outside the joint limits; the seed is returned
  kStartInCollision,  // the start configuration penetrates an obstacle; the seed is returned
  kGoalInCollision,   // the goal configuration penetrates an obstacle; the seed is returned
};
[[nodiscard]] const char* ToString(StompStatus status);

// When to stop. Stomp polls it before each iteration, and the deadline and the cancel flag also
// within one: after the noise of every 8 rollouts and after every rollout cost evaluation (new
// and re-costed kept rollouts), so a stop overshoots by about one StompCost::Evaluate (or a few
// ms of noise sampling at 7 joints x 1000 waypoints), not by a whole iteration. An iteration
// cut short is discarded whole: the result is that of the completed iterations. Not interrupted:
// the seed's evaluation and an iteration's update (one more Evaluate). Polling consumes no random
// numbers and allocates nothing, so a solve that is not stopped is bit for bit the same. A
// default object never stops.
struct Termination {
  std::optional<std::chrono::steady_clock::time_point> deadline;  // stop at or after this time
  const std::atomic<bool>* cancel = nullptr;  // stop when it reads true (not owned)
  int max_iterations = INT_MAX;               // extra cap on top of StompParams::iterations

  enum class Reason { kContinue, kIterationCap, kDeadline, kCancelled };
  // Why to stop before starting iteration `iterations_done` (0-based); cancel wins over the
  // deadline, which wins over the cap.
  [[nodiscard]] Reason Check(int iterations_done) const;
  // The cancel flag and the deadline only (kContinue, kCancelled or kDeadline, cancel first): the
  // poll inside an iteration. One relaxed atomic load and one steady_clock::now(); no allocation.
  [[nodiscard]] Reason CheckInterrupt() const;
};

// What STOMP optimises: per-waypoint state costs of a trajectory. One object per thread; it
// may keep scratch (hence non-const). Implementations must not allocate if the caller needs an
// allocation-free solve.
class StompCost {
 public:
  virtual ~StompCost() = default;
  [[nodiscard]] virtual int num_joints() const = 0;
  // trajectory: rows = joints, cols = N waypoints dt seconds apart. Writes costs (size N, each
  // finite and >= 0 for sensible behaviour) and returns true when the trajectory is valid.
  virtual bool Evaluate(const Eigen::Ref<const Eigen::MatrixXd>& trajectory, double dt,
                        Eigen::Ref<Eigen::VectorXd> costs) = 0;
  // The same for a noisy rollout, whose costs only weigh the update and whose validity is not
  // used: a cost may check it more cheaply (the update's candidate is checked by Evaluate).
  // A writable Ref is a view, passed by value like Evaluate's.
  virtual void EvaluateRollout(
      const Eigen::Ref<const Eigen::MatrixXd>& trajectory, double dt,
      Eigen::Ref<Eigen::VectorXd> costs) {  // NOLINT(performance-unnecessary-value-param)
    Evaluate(trajectory, dt, costs);
  }
  // True when the single configuration q (size num_joints) is valid (collision-free).
  [[nodiscard]] virtual bool IsValid(const Eigen::Ref<const Eigen::VectorXd>& q) = 0;
  // True when Evaluate gives the same costs and validity for the same trajectory and dt as long
  // as the object lives (e.g. a fixed scene and a fixed human field). Stomp then reuses a kept
  // rollout's costs from the iteration that computed them instead of re-costing it: the same
  // result with fewer evaluations. The default (false) suits a cost that may change between
  // calls, whose kept rollouts are re-costed every iteration (StompParams::recost_reused).
  [[nodiscard]] virtual bool IsStationary() const { return false; }
};

// Per-solve overrides of StompParams.
struct SolveOptions {
  std::optional<uint64_t> rng_seed;  // noise seed; default StompParams::seed
  // Start-to-goal time, s (> 0; sets dt for the cost's smoothness term); default
  // StompParams::duration. R, R^-1 and M do not depend on it.
  std::optional<double> duration;
};

// Result of a solve. trajectory: rows = joints, cols = waypoints.
struct StompResult {
  StompStatus status = StompStatus::kInvalidInput;
  std::string message;               // what happened, with values
  Eigen::MatrixXd trajectory;        // best valid trajectory, or see StompStatus
  bool valid = false;                // trajectory is valid
  double cost = 0.0;                 // sum of the state costs of `trajectory`
  double seed_cost = 0.0;            // sum of the state costs of the (clamped) seed
  bool seed_valid = false;           // the seed was valid
  int iterations = 0;                // iterations completed (one cut short is not counted)
  int best_iteration = -1;           // iteration that produced `trajectory` (-1: the seed)
  uint64_t rng_seed = 0;             // the noise seed used (echo for replay)
  double dt = 0.0;                   // time between waypoints the cost was evaluated with, s
  std::vector<double> cost_history;  // the mean's cost after each completed iteration
};

// Per-instance (per-thread) scratch of Stomp::Solve: rollouts, noise, costs, the RNG. Sized
// on first use; reusing it for solves of the same shape allocates nothing.
class StompWorkspace {
 public:
  StompWorkspace() = default;

 private:
  friend class Stomp;
  void Prepare(int joints, int waypoints, int max_rollouts, int stored_rollouts, int iterations);

  int joints_ = 0;
  int waypoints_ = 0;
  std::mt19937_64 rng_;
  NormalSampler normal_;
  std::vector<Eigen::MatrixXd> params_;         // rollout trajectories (joints x N)
  std::vector<Eigen::MatrixXd> noise_;          // rollout noise (joints x N)
  std::vector<Eigen::MatrixXd> stored_params_;  // kept rollouts
  Eigen::MatrixXd stored_costs_;                // N x stored
  int num_stored_ = 0;
  Eigen::MatrixXd costs_;              // N x rollouts (column = rollout)
  Eigen::MatrixXd probabilities_;      // N x rollouts
  Eigen::VectorXd total_costs_;        // per rollout
  std::vector<int> order_;             // rollout ranking scratch
  Eigen::MatrixXd z_;                  // joints x N standard normals
  Eigen::MatrixXd z_all_, noise_all_;  // (new rollouts * joints) x N, batched sampling
  Eigen::MatrixXd mean_, candidate_, best_, lowest_;
  Eigen::MatrixXd update_raw_, update_;  // joints x N
  Eigen::VectorXd mean_costs_, candidate_costs_;
};

class Stomp {
 public:
  // lower/upper: per-joint position limits (size = DoF = stddev size; -inf/+inf allowed for
  // continuous joints). Throws std::invalid_argument naming the field for invalid params (N < 7,
  // rollouts < 1, stddev size != DoF or a negative/non-finite entry, h <= 0, duration <= 0,
  // decay outside (0, 1], ...) or limits (size mismatch, NaN, lower > upper).
  Stomp(const StompParams& params, const Eigen::Ref<const Eigen::VectorXd>& lower,
        const Eigen::Ref<const Eigen::VectorXd>& upper);

  [[nodiscard]] const StompParams& params() const { return params_; }
  [[nodiscard]] int num_joints() const { return static_cast<int>(lower_.size()); }
  [[nodiscard]] double dt() const { return dt_; }
  // Finite-difference precision matrix R = A^T A of the padded 5-point acceleration stencil,
  // scaled so that max(R^-1) = 1 (N x N).
  [[nodiscard]] const Eigen::MatrixXd& R() const { return R_; }
  // R^-1, max-normalised to 1 (N x N): the noise covariance per joint, before the stddev.
  [[nodiscard]] const Eigen::MatrixXd& R_inverse() const { return R_inv_; }
  // Smoothing matrix M: R^-1 with each column scaled so its diagonal element is 1/N (before
  // pinning), and the pinned version with unit first and last rows (N x N).
  [[nodiscard]] const Eigen::MatrixXd& smoothing_matrix_unpinned() const { return M_unpinned_; }
  [[nodiscard]] const Eigen::MatrixXd& smoothing_matrix() const { return M_; }

  // Straight joint-space line from start to goal with N = params().waypoints columns; the end
  // columns are start and goal bit for bit.
  [[nodiscard]] Eigen::MatrixXd StraightLine(const Eigen::Ref<const Eigen::VectorXd>& start,
                                             const Eigen::Ref<const Eigen::VectorXd>& goal) const;

  // Optimises `seed` (rows = DoF, cols = N; column 0 is the start, column N-1 the goal, both
  // kept bit for bit) against `cost`. Evaluates the seed first and never returns a trajectory
  // worse than a valid seed. Deterministic for a noise seed (options.rng_seed, else
  // params().seed). The deadline and cancel flag of `termination` are honoured within an
  // iteration too (see Termination): a solve they stop after k completed iterations returns the
  // trajectory of a solve capped at k iterations (Termination::max_iterations) with the same noise
  // seed. Throws std::invalid_argument only for a shape mismatch (seed or cost DoF) or
  // a non-positive duration override; every other problem is a status in the result.
  [[nodiscard]] StompResult Solve(const Eigen::Ref<const Eigen::MatrixXd>& seed, StompCost& cost,
                                  const Termination& termination, StompWorkspace& ws,
                                  const SolveOptions& options = {}) const;
  // As Solve, writing into *result; once ws and *result have the right sizes (after one solve of
  // the same shape) the iterations allocate nothing.
  void SolveInto(const Eigen::Ref<const Eigen::MatrixXd>& seed, StompCost& cost,
                 const Termination& termination, StompWorkspace& ws, const SolveOptions& options,
                 StompResult* result) const;

  // Draws one noise sample (rows = DoF, cols = N): row d = scale * stddev[d] * L z with
  // L L^T = R^-1 and z ~ N(0, I); the first and last columns are exactly zero.
  void SampleNoise(std::mt19937_64& rng, double scale, Eigen::Ref<Eigen::MatrixXd> z,
                   Eigen::Ref<Eigen::MatrixXd> noise) const;

  // Per-timestep probabilities of the rollouts: for row t of costs (N x K, column = rollout),
  // P(t, k) = exp(-h (S(t,k) - min_k) / (max_k - min_k + 1e-8)) normalised over k. Non-finite
  // costs get probability 0 (all non-finite: uniform).
  static void ComputeProbabilities(const Eigen::Ref<const Eigen::MatrixXd>& costs, double h,
                                   Eigen::Ref<Eigen::MatrixXd> probabilities);

 private:
  // Noise of the first `count` rollouts of ws (as `count` SampleNoise calls, in products of a
  // few rollouts). Polls termination.CheckInterrupt() between them and returns its reason when
  // it fires (the noise is then incomplete), else kContinue.
  [[nodiscard]] Termination::Reason SampleRolloutNoise(StompWorkspace& ws, double scale, int count,
                                                       const Termination& termination) const;

  // The steps of SolveInto, in order. A solve's scalars between iterations (defined in stomp.cc).
  struct SolveState;
  // dt of a solve over `duration` s; throws std::invalid_argument for a non-positive duration
  // or a seed or cost of another shape.
  [[nodiscard]] double CheckShapes(const Eigen::Ref<const Eigen::MatrixXd>& seed,
                                   const StompCost& cost, double duration) const;
  // True (with the status and message in *out) for a seed that cannot be optimised: a
  // non-finite entry, an end outside the limits, an end in collision.
  [[nodiscard]] bool RejectSeed(const Eigen::Ref<const Eigen::MatrixXd>& seed, StompCost& cost,
                                StompResult* out) const;
  // Makes the clamped seed the first mean (and the best when valid); false (with the status in
  // *out) when its cost is not finite.
  [[nodiscard]] bool StartFromSeed(const Eigen::Ref<const Eigen::MatrixXd>& seed, StompCost& cost,
                                   StompWorkspace& ws, SolveState& s, StompResult* out) const;
  // Draws and costs the new rollouts and brings in the kept ones; *active = rollouts ready.
  // Returns the interrupt that cut the iteration short (counting its evaluations in s), else
  // kContinue.
  [[nodiscard]] Termination::Reason EvaluateRollouts(StompCost& cost,
                                                     const Termination& termination,
                                                     StompWorkspace& ws, SolveState& s,
                                                     int* active) const;
  // ws.candidate_ = the mean moved by the smoothed probability-weighted noise of `active`
  // rollouts, interior clamped.
  void ComputeCandidate(StompWorkspace& ws, int active) const;
  // Stores the reused_rollouts cheapest of the first `ranked` rollouts for the next iteration.
  void KeepBestRollouts(StompWorkspace& ws, int ranked) const;
  // Makes the candidate the mean unless it is worse than a valid mean; tracks best and lowest
  // and counts calm iterations.
  void AcceptCandidate(bool candidate_valid, double candidate_cost, int iteration,
                       StompWorkspace& ws, SolveState& s, StompResult* out) const;
  // One iteration; false when an interrupt cut it short (s.stop says which; nothing changed).
  [[nodiscard]] bool Iterate(int iteration, StompCost& cost, const Termination& termination,
                             StompWorkspace& ws, SolveState& s, StompResult* out) const;
  // The result after `iterations` completed ones: trajectory, cost, status and message.
  void Conclude(int iterations, const StompWorkspace& ws, const SolveState& s,
                StompResult* out) const;

  StompParams params_;
  Eigen::VectorXd lower_, upper_, stddev_;
  double dt_;
  Eigen::MatrixXd R_, R_inv_, L_transpose_, M_unpinned_, M_, M_transpose_;
};

}  // namespace foresight::planning
