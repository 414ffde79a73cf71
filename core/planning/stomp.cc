#include "core/planning/stomp.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "core/common/demand.h"

namespace foresight::planning {
namespace {

// Central 5-point second-derivative stencil (the 1/dt^2 factor cancels in the normalisation).
constexpr double kAccelerationStencil[5] = {-1.0 / 12.0, 16.0 / 12.0, -30.0 / 12.0, 16.0 / 12.0,
                                            -1.0 / 12.0};
constexpr int kPad = 2;  // stencil half-width: the padding that holds the fixed outside values
constexpr double kProbabilityEpsilon = 1e-8;
// Rollouts whose noise is drawn and multiplied between two polls of the termination (a few ms at
// 7 joints x 1000 waypoints: a 0.2 s deadline there is overrun by 2-5 ms). Each row of
// MultiplyUpperTriangular's result is summed over the columns in the same order whatever other rows
// are in the block, so the chunking does not change the noise.
constexpr int kNoiseChunk = 8;

// out = z * U for U upper triangular (N x N), one matrix-vector product per column of out:
// column t is z's first t + 1 columns times U's column t. Unlike Eigen's triangular
// matrix-matrix product, whose blocking buffer goes to the heap once N reaches about 128, this
// allocates nothing at any size, so that sampling noise in a STOMP iteration never does.
void MultiplyUpperTriangular(const Eigen::Ref<const Eigen::MatrixXd>& z, const Eigen::MatrixXd& U,
                             Eigen::Ref<Eigen::MatrixXd> out) {
  for (Eigen::Index t = 0; t < U.cols(); ++t) {
    out.col(t).noalias() = z.leftCols(t + 1) * U.col(t).head(t + 1);
  }
}

[[noreturn]] void Invalid(const std::string& what) {
  throw std::invalid_argument("StompParams: " + what);
}

// Clamps the interior columns of x to [lower, upper] and copies the end columns from `ends`.
void ClampInterior(Eigen::MatrixXd& x, const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                   const Eigen::MatrixXd& ends) {
  const Eigen::Index n = x.cols();
  for (Eigen::Index t = 1; t + 1 < n; ++t) {
    for (Eigen::Index d = 0; d < x.rows(); ++d) x(d, t) = std::clamp(x(d, t), lower[d], upper[d]);
  }
  x.col(0) = ends.col(0);
  x.col(n - 1) = ends.col(n - 1);
}

}  // namespace

const char* ToString(StompStatus status) {
  switch (status) {
    case StompStatus::kSolved:
      return "solved";
    case StompStatus::kInfeasible:
      return "infeasible";
    case StompStatus::kCancelled:
      return "cancelled";
    case StompStatus::kOutOfTime:
      return "out of time";
    case StompStatus::kInvalidInput:
      return "invalid input";
    case StompStatus::kStartInCollision:
      return "start in collision";
    case StompStatus::kGoalInCollision:
      return "goal in collision";
  }
  return "unknown";
}

Termination::Reason Termination::CheckInterrupt() const {
  if (cancel != nullptr && cancel->load(std::memory_order_relaxed)) return Reason::kCancelled;
  if (deadline && std::chrono::steady_clock::now() >= *deadline) return Reason::kDeadline;
  return Reason::kContinue;
}

Termination::Reason Termination::Check(int iterations_done) const {
  const Reason interrupt = CheckInterrupt();
  if (interrupt != Reason::kContinue) return interrupt;
  if (iterations_done >= max_iterations) return Reason::kIterationCap;
  return Reason::kContinue;
}

void StompWorkspace::Prepare(int joints, int waypoints, int max_rollouts, int stored_rollouts,
                             int iterations) {
  static_cast<void>(iterations);
  joints_ = joints;
  waypoints_ = waypoints;
  const auto size_all = [&](std::vector<Eigen::MatrixXd>& v, int count) {
    v.resize(static_cast<size_t>(count));
    for (Eigen::MatrixXd& m : v) m.resize(joints, waypoints);
  };
  size_all(params_, max_rollouts);
  size_all(noise_, max_rollouts);
  size_all(stored_params_, stored_rollouts);
  stored_costs_.resize(waypoints, stored_rollouts);
  costs_.resize(waypoints, max_rollouts);
  probabilities_.resize(waypoints, max_rollouts);
  total_costs_.resize(max_rollouts);
  order_.resize(static_cast<size_t>(max_rollouts));
  z_.resize(joints, waypoints);
  z_all_.resize(static_cast<Eigen::Index>(max_rollouts) * joints, waypoints);
  noise_all_.resize(static_cast<Eigen::Index>(max_rollouts) * joints, waypoints);
  for (Eigen::MatrixXd* m : {&mean_, &candidate_, &best_, &lowest_, &update_raw_, &update_}) {
    m->resize(joints, waypoints);
  }
  mean_costs_.resize(waypoints);
  candidate_costs_.resize(waypoints);
  num_stored_ = 0;
}

Stomp::Stomp(const StompParams& params, const Eigen::Ref<const Eigen::VectorXd>& lower,
             const Eigen::Ref<const Eigen::VectorXd>& upper)
    : params_(params), lower_(lower), upper_(upper) {
  std::ostringstream msg;
  const auto fail = [&msg]() { Invalid(msg.str()); };
  if (params.waypoints < 7) {
    msg << "waypoints must be >= 7, got " << params.waypoints;
    fail();
  }
  if (params.rollouts < 1) {
    msg << "rollouts must be >= 1, got " << params.rollouts;
    fail();
  }
  if (params.reused_rollouts < 0) {
    msg << "reused_rollouts must be >= 0, got " << params.reused_rollouts;
    fail();
  }
  if (params.iterations < 0) {
    msg << "iterations must be >= 0, got " << params.iterations;
    fail();
  }
  if (!(params.h > 0.0 && std::isfinite(params.h))) {
    msg << "h must be positive and finite, got " << params.h;
    fail();
  }
  if (!(params.duration > 0.0 && std::isfinite(params.duration))) {
    msg << "duration must be positive and finite, got " << params.duration << " s";
    fail();
  }
  if (!(params.stddev_decay > 0.0 && params.stddev_decay <= 1.0)) {
    msg << "stddev_decay must be in (0, 1], got " << params.stddev_decay;
    fail();
  }
  if (!(params.convergence_tolerance >= 0.0 && std::isfinite(params.convergence_tolerance))) {
    msg << "convergence_tolerance must be finite and >= 0, got " << params.convergence_tolerance;
    fail();
  }
  if (params.convergence_iterations < 1) {
    msg << "convergence_iterations must be >= 1, got " << params.convergence_iterations;
    fail();
  }
  const Eigen::Index dof = lower.size();
  if (dof < 1 || upper.size() != dof) {
    msg << "joint limits: lower has " << lower.size() << " entries, upper " << upper.size();
    fail();
  }
  if (!params.stddev.empty() && static_cast<Eigen::Index>(params.stddev.size()) != dof) {
    msg << "stddev has " << params.stddev.size() << " entries for " << dof << " joints";
    fail();
  }
  stddev_.resize(dof);
  for (Eigen::Index d = 0; d < dof; ++d) {
    const double s = params.stddev.empty() ? kDefaultStddev : params.stddev[static_cast<size_t>(d)];
    if (!(s >= 0.0 && std::isfinite(s))) {
      msg << "stddev[" << d << "] must be finite and >= 0, got " << s;
      fail();
    }
    stddev_[d] = s;
    if (std::isnan(lower[d]) || std::isnan(upper[d]) || lower[d] > upper[d]) {
      msg << "joint limits of joint " << d << " are invalid: [" << lower[d] << ", " << upper[d]
          << "]";
      fail();
    }
  }

  const int n = params.waypoints;
  dt_ = params.duration / (n - 1);

  // A on the padded grid: row i applies the stencil centred at padded index i; the pad entries
  // stand for the fixed values outside the optimised waypoints, so R is the interior block.
  const int padded = n + 2 * kPad;
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(padded, padded);
  for (int i = 0; i < padded; ++i) {
    for (int j = 0; j < 5; ++j) {
      const int col = i + j - 2;
      if (col >= 0 && col < padded) A(i, col) = kAccelerationStencil[j];
    }
  }
  const Eigen::MatrixXd R_padded = A.transpose() * A;
  R_ = R_padded.block(kPad, kPad, n, n);
  const Eigen::LLT<Eigen::MatrixXd> llt(R_);
  FORESIGHT_DEMAND(llt.info() == Eigen::Success);
  R_inv_ = llt.solve(Eigen::MatrixXd::Identity(n, n));
  R_inv_ = 0.5 * (R_inv_ + R_inv_.transpose()).eval();
  const double max_value = R_inv_.cwiseAbs().maxCoeff();
  R_inv_ /= max_value;
  R_ *= max_value;

  const Eigen::LLT<Eigen::MatrixXd> noise_llt(R_inv_);
  FORESIGHT_DEMAND(noise_llt.info() == Eigen::Success);
  L_transpose_ = noise_llt.matrixL().transpose();

  M_unpinned_ = R_inv_;
  for (int t = 0; t < n; ++t) M_unpinned_.col(t) /= (n * M_unpinned_(t, t));
  M_ = M_unpinned_;
  M_.row(0).setZero();
  M_(0, 0) = 1.0;
  M_.row(n - 1).setZero();
  M_(n - 1, n - 1) = 1.0;
  M_transpose_ = M_.transpose();
}

Eigen::MatrixXd Stomp::StraightLine(const Eigen::Ref<const Eigen::VectorXd>& start,
                                    const Eigen::Ref<const Eigen::VectorXd>& goal) const {
  if (start.size() != num_joints() || goal.size() != num_joints()) {
    std::ostringstream msg;
    msg << "Stomp::StraightLine: start has " << start.size() << " and goal " << goal.size()
        << " entries for " << num_joints() << " joints";
    throw std::invalid_argument(msg.str());
  }
  const int n = params_.waypoints;
  Eigen::MatrixXd line(num_joints(), n);
  for (int t = 0; t < n; ++t) {
    const double s = static_cast<double>(t) / (n - 1);
    line.col(t) = start + s * (goal - start);
  }
  line.col(0) = start;
  line.col(n - 1) = goal;
  return line;
}

void Stomp::SampleNoise(std::mt19937_64& rng, double scale, Eigen::Ref<Eigen::MatrixXd> z,
                        Eigen::Ref<Eigen::MatrixXd> noise) const {
  const NormalSampler normal;
  FORESIGHT_DEMAND(z.rows() == num_joints() && z.cols() == params_.waypoints);
  FORESIGHT_DEMAND(noise.rows() == num_joints() && noise.cols() == params_.waypoints);
  for (Eigen::Index t = 0; t < z.cols(); ++t) {
    for (Eigen::Index d = 0; d < z.rows(); ++d) z(d, t) = normal(rng);
  }
  // Row d of noise = (L z_d)^T = z_d^T L^T.
  MultiplyUpperTriangular(z, L_transpose_, noise);
  for (Eigen::Index d = 0; d < noise.rows(); ++d) noise.row(d) *= scale * stddev_[d];
  noise.col(0).setZero();
  noise.col(noise.cols() - 1).setZero();
}

Termination::Reason Stomp::SampleRolloutNoise(StompWorkspace& ws, double scale, int count,
                                              const Termination& termination) const {
  const int dof = num_joints();
  const int n = params_.waypoints;
  // Same draw order as `count` SampleNoise calls: rollout, then waypoint, then joint; the polls
  // between chunks draw nothing.
  for (int first = 0; first < count; first += kNoiseChunk) {
    const int last = std::min(first + kNoiseChunk, count);
    for (int k = first; k < last; ++k) {
      for (int t = 0; t < n; ++t) {
        for (int d = 0; d < dof; ++d) ws.z_all_(k * dof + d, t) = ws.normal_(ws.rng_);
      }
    }
    const Eigen::Index row = static_cast<Eigen::Index>(first) * dof;
    const Eigen::Index rows = static_cast<Eigen::Index>(last - first) * dof;
    MultiplyUpperTriangular(ws.z_all_.middleRows(row, rows), L_transpose_,
                            ws.noise_all_.middleRows(row, rows));
    const Termination::Reason reason = termination.CheckInterrupt();
    if (reason != Termination::Reason::kContinue) return reason;
  }
  for (int k = 0; k < count; ++k) {
    Eigen::MatrixXd& noise = ws.noise_[k];
    for (int d = 0; d < dof; ++d) {
      noise.row(d) = (scale * stddev_[d]) * ws.noise_all_.row(k * dof + d);
    }
    noise.col(0).setZero();
    noise.col(n - 1).setZero();
  }
  return Termination::Reason::kContinue;
}

void Stomp::ComputeProbabilities(const Eigen::Ref<const Eigen::MatrixXd>& costs, double h,
                                 Eigen::Ref<Eigen::MatrixXd> probabilities) {
  FORESIGHT_DEMAND(probabilities.rows() == costs.rows() && probabilities.cols() == costs.cols());
  const Eigen::Index k = costs.cols();
  for (Eigen::Index t = 0; t < costs.rows(); ++t) {
    // A rollout whose cost is not finite (a misbehaving cost) gets no weight and does not
    // stretch the normalisation.
    double lo = std::numeric_limits<double>::infinity();
    double hi = -std::numeric_limits<double>::infinity();
    for (Eigen::Index r = 0; r < k; ++r) {
      const double c = costs(t, r);
      if (!std::isfinite(c)) continue;
      lo = std::min(lo, c);
      hi = std::max(hi, c);
    }
    if (!(lo <= hi)) {  // no finite cost at this timestep: no preference
      probabilities.row(t).setConstant(1.0 / static_cast<double>(k));
      continue;
    }
    const double scale = h / (hi - lo + kProbabilityEpsilon);
    double sum = 0.0;
    for (Eigen::Index r = 0; r < k; ++r) {
      const double c = costs(t, r);
      const double p = std::isfinite(c) ? std::exp(-scale * (c - lo)) : 0.0;
      probabilities(t, r) = p;
      sum += p;
    }
    // sum >= 1: the minimum rollout contributes exp(0).
    for (Eigen::Index r = 0; r < k; ++r) probabilities(t, r) /= sum;
  }
}

StompResult Stomp::Solve(const Eigen::Ref<const Eigen::MatrixXd>& seed, StompCost& cost,
                         const Termination& termination, StompWorkspace& ws,
                         const SolveOptions& options) const {
  StompResult result;
  SolveInto(seed, cost, termination, ws, options, &result);
  return result;
}

// What one solve carries from iteration to iteration besides the workspace's matrices.
struct Stomp::SolveState {
  double dt = 0.0;
  bool mean_valid = false;
  double mean_cost = 0.0;
  double best_cost = std::numeric_limits<double>::infinity();  // of ws.best_; inf = none valid
  double lowest_cost = 0.0;                                    // of ws.lowest_
  int calm_iterations = 0;  // consecutive iterations that changed the valid mean's cost little
  double scale = 1.0;       // noise scale of the next iteration (stddev_decay per iteration)
  bool recost = false;      // kept rollouts are evaluated again (the cost is not stationary)
  Termination::Reason stop = Termination::Reason::kIterationCap;
  bool converged = false;
  // Set when the deadline or cancel cut an iteration short: its rollout evaluations done and due.
  int cut_evaluations = -1;
  int due_evaluations = 0;
};

double Stomp::CheckShapes(const Eigen::Ref<const Eigen::MatrixXd>& seed, const StompCost& cost,
                          double duration) const {
  if (!(duration > 0.0 && std::isfinite(duration))) {
    std::ostringstream msg;
    msg << "Stomp::Solve: duration must be positive and finite, got " << duration << " s";
    throw std::invalid_argument(msg.str());
  }
  const int dof = num_joints();
  const int n = params_.waypoints;
  if (seed.rows() != dof || seed.cols() != n || cost.num_joints() != dof) {
    std::ostringstream msg;
    msg << "Stomp::Solve: expected a " << dof << " x " << n << " seed and a " << dof
        << "-joint cost, got a " << seed.rows() << " x " << seed.cols() << " seed and a "
        << cost.num_joints() << "-joint cost";
    throw std::invalid_argument(msg.str());
  }
  return duration / (n - 1);
}

bool Stomp::RejectSeed(const Eigen::Ref<const Eigen::MatrixXd>& seed, StompCost& cost,
                       StompResult* out) const {
  const int dof = num_joints();
  const int n = params_.waypoints;
  const auto reject = [out](StompStatus status, const std::string& message) {
    out->status = status;
    out->message = message;
    return true;
  };
  // Bad values are outcomes, not exceptions: report which entry is wrong.
  for (int t = 0; t < n; ++t) {
    for (int d = 0; d < dof; ++d) {
      if (!std::isfinite(seed(d, t))) {
        std::ostringstream msg;
        msg << "seed waypoint " << t << " joint " << d << " is not finite (" << seed(d, t) << ")";
        return reject(StompStatus::kInvalidInput, msg.str());
      }
    }
  }
  for (int end = 0; end < 2; ++end) {
    const int t = end == 0 ? 0 : n - 1;
    for (int d = 0; d < dof; ++d) {
      if (seed(d, t) < lower_[d] || seed(d, t) > upper_[d]) {
        std::ostringstream msg;
        msg << (end == 0 ? "start" : "goal") << " joint " << d << " = " << seed(d, t)
            << " outside its limits [" << lower_[d] << ", " << upper_[d] << "]";
        return reject(StompStatus::kInvalidInput, msg.str());
      }
    }
  }
  if (!cost.IsValid(seed.col(0))) {
    return reject(StompStatus::kStartInCollision,
                  "the start configuration is in collision with a static obstacle");
  }
  if (!cost.IsValid(seed.col(n - 1))) {
    return reject(StompStatus::kGoalInCollision,
                  "the goal configuration is in collision with a static obstacle");
  }
  return false;
}

bool Stomp::StartFromSeed(const Eigen::Ref<const Eigen::MatrixXd>& seed, StompCost& cost,
                          StompWorkspace& ws, SolveState& s, StompResult* out) const {
  // The seed, interior clamped to the limits, is the first mean.
  ws.mean_ = seed;
  ClampInterior(ws.mean_, lower_, upper_, ws.mean_);
  s.mean_valid = cost.Evaluate(ws.mean_, s.dt, ws.mean_costs_);
  s.mean_cost = ws.mean_costs_.sum();
  if (!std::isfinite(s.mean_cost)) {
    out->status = StompStatus::kInvalidInput;
    out->message = "the cost of the seed is not finite (NaN in the scene or the cost?)";
    return false;
  }
  out->seed_cost = s.mean_cost;
  out->seed_valid = s.mean_valid;
  if (s.mean_valid) {
    ws.best_ = ws.mean_;
    s.best_cost = s.mean_cost;
  }
  ws.lowest_ = ws.mean_;
  s.lowest_cost = s.mean_cost;
  return true;
}

Termination::Reason Stomp::EvaluateRollouts(StompCost& cost, const Termination& termination,
                                            StompWorkspace& ws, SolveState& s, int* active) const {
  const int new_rollouts = params_.rollouts;
  // Until the update, an iteration writes only rollout scratch (params_, noise_, costs_): the
  // mean, best, lowest, kept rollouts and history are those of the last completed one, so an
  // interrupted iteration is dropped by leaving the loop.
  *active = 0;
  int evaluations = 0;
  Termination::Reason interrupt = SampleRolloutNoise(ws, s.scale, new_rollouts, termination);
  for (int r = 0; r < new_rollouts && interrupt == Termination::Reason::kContinue; ++r, ++*active) {
    Eigen::MatrixXd& noise = ws.noise_[*active];
    Eigen::MatrixXd& rollout = ws.params_[*active];
    rollout = ws.mean_ + noise;
    ClampInterior(rollout, lower_, upper_, ws.mean_);
    noise = rollout - ws.mean_;  // the clamped noise is what the update averages
    cost.EvaluateRollout(rollout, s.dt, ws.costs_.col(*active));
    ++evaluations;
    interrupt = termination.CheckInterrupt();
  }
  for (int k = 0; k < ws.num_stored_ && interrupt == Termination::Reason::kContinue;
       ++k, ++*active) {
    Eigen::MatrixXd& rollout = ws.params_[*active];
    rollout = ws.stored_params_[k];
    ws.noise_[*active] = rollout - ws.mean_;
    if (s.recost) {
      cost.EvaluateRollout(rollout, s.dt, ws.costs_.col(*active));
      ++evaluations;
      interrupt = termination.CheckInterrupt();
    } else {
      ws.costs_.col(*active) = ws.stored_costs_.col(k);
    }
  }
  if (interrupt != Termination::Reason::kContinue) {
    s.cut_evaluations = evaluations;
    s.due_evaluations = new_rollouts + (s.recost ? ws.num_stored_ : 0);
  }
  return interrupt;
}

void Stomp::ComputeCandidate(StompWorkspace& ws, int active) const {
  ComputeProbabilities(ws.costs_.leftCols(active), params_.h, ws.probabilities_.leftCols(active));
  ws.update_raw_.setZero();
  for (int r = 0; r < active; ++r) {
    ws.update_raw_.noalias() += ws.noise_[r] * ws.probabilities_.col(r).asDiagonal();
  }
  ws.update_.noalias() = ws.update_raw_ * M_transpose_;
  ws.candidate_ = ws.mean_ + ws.update_;
  ClampInterior(ws.candidate_, lower_, upper_, ws.mean_);
}

void Stomp::KeepBestRollouts(StompWorkspace& ws, int ranked) const {
  for (int r = 0; r < ranked; ++r) {
    ws.total_costs_[r] = ws.costs_.col(r).sum();
    ws.order_[static_cast<size_t>(r)] = r;
  }
  ws.num_stored_ = std::min(params_.reused_rollouts, ranked);
  std::partial_sort(ws.order_.begin(), ws.order_.begin() + ws.num_stored_,
                    ws.order_.begin() + ranked,
                    [&ws](int a, int b) { return ws.total_costs_[a] < ws.total_costs_[b]; });
  for (int k = 0; k < ws.num_stored_; ++k) {
    const int r = ws.order_[static_cast<size_t>(k)];
    ws.stored_params_[k] = ws.params_[r];
    ws.stored_costs_.col(k) = ws.costs_.col(r);
  }
}

void Stomp::AcceptCandidate(bool candidate_valid, double candidate_cost, int iteration,
                            StompWorkspace& ws, SolveState& s, StompResult* out) const {
  // Accept unless the mean was valid and the update made it worse (reference/stomp.md 6.5).
  const bool finite = std::isfinite(candidate_cost);
  if (finite && !(s.mean_valid && candidate_cost > s.mean_cost)) {
    const double previous = s.mean_cost;
    ws.mean_.swap(ws.candidate_);
    ws.mean_costs_.swap(ws.candidate_costs_);
    s.mean_cost = candidate_cost;
    s.mean_valid = candidate_valid;
    if (s.mean_valid && s.mean_cost < s.best_cost) {
      ws.best_ = ws.mean_;
      s.best_cost = s.mean_cost;
      out->best_iteration = iteration;
    }
    if (s.mean_cost < s.lowest_cost) {
      ws.lowest_ = ws.mean_;
      s.lowest_cost = s.mean_cost;
    }
    const double change = std::abs(previous - s.mean_cost) / std::max(std::abs(previous), 1e-12);
    s.calm_iterations =
        (s.mean_valid && change < params_.convergence_tolerance) ? s.calm_iterations + 1 : 0;
  } else {
    s.calm_iterations = s.mean_valid ? s.calm_iterations + 1 : 0;
  }
}

bool Stomp::Iterate(int iteration, StompCost& cost, const Termination& termination,
                    StompWorkspace& ws, SolveState& s, StompResult* out) const {
  int active = 0;
  const Termination::Reason interrupt = EvaluateRollouts(cost, termination, ws, s, &active);
  if (interrupt != Termination::Reason::kContinue) {
    s.stop = interrupt;
    return false;
  }
  // The current mean takes part as a zero-noise rollout: "stay" is always an option.
  ws.params_[active] = ws.mean_;
  ws.noise_[active].setZero();
  ws.costs_.col(active) = ws.mean_costs_;
  ++active;

  ComputeCandidate(ws, active);
  const bool candidate_valid = cost.Evaluate(ws.candidate_, s.dt, ws.candidate_costs_);
  const double candidate_cost = ws.candidate_costs_.sum();
  // Keep the best rollouts (new and reused, not the mean) for the next iteration.
  KeepBestRollouts(ws, active - 1);
  AcceptCandidate(candidate_valid, candidate_cost, iteration, ws, s, out);
  out->cost_history.push_back(s.mean_cost);
  s.scale *= params_.stddev_decay;
  return true;
}

void Stomp::Conclude(int iterations, const StompWorkspace& ws, const SolveState& s,
                     StompResult* out) const {
  out->iterations = iterations;
  if (std::isfinite(s.best_cost)) {
    out->trajectory = ws.best_;
    out->cost = s.best_cost;
    out->valid = true;
  } else {
    out->trajectory = ws.lowest_;
    out->cost = s.lowest_cost;
    out->valid = false;
  }
  std::ostringstream msg;
  switch (s.stop) {
    case Termination::Reason::kCancelled:
      out->status = StompStatus::kCancelled;
      msg << "cancelled after " << iterations << " iterations";
      break;
    case Termination::Reason::kDeadline:
      out->status = StompStatus::kOutOfTime;
      msg << "deadline reached after " << iterations << " iterations";
      break;
    default:
      out->status = out->valid ? StompStatus::kSolved : StompStatus::kInfeasible;
      msg << (out->valid ? "solved" : "no valid trajectory") << " after " << iterations
          << " iterations" << (s.converged ? " (converged)" : "");
      break;
  }
  if (s.cut_evaluations >= 0) {
    msg << " (iteration " << iterations + 1 << " was cut short ";
    if (s.cut_evaluations == 0) {
      msg << "while drawing its noise";
    } else {
      msg << "after " << s.cut_evaluations << " of its " << s.due_evaluations
          << " rollout evaluations";
    }
    msg << " and discarded)";
  }
  msg << "; cost " << out->cost << (out->valid ? " (valid)" : " (invalid)") << ", seed cost "
      << out->seed_cost << (out->seed_valid ? " (valid)" : " (invalid)") << ", rng seed "
      << out->rng_seed;
  out->message = msg.str();
}

void Stomp::SolveInto(const Eigen::Ref<const Eigen::MatrixXd>& seed, StompCost& cost,
                      const Termination& termination, StompWorkspace& ws,
                      const SolveOptions& options, StompResult* result) const {
  FORESIGHT_DEMAND(result != nullptr);
  SolveState s;
  s.dt = CheckShapes(seed, cost, options.duration.value_or(params_.duration));
  StompResult& out = *result;
  out.rng_seed = options.rng_seed.value_or(params_.seed);
  out.dt = s.dt;
  out.iterations = 0;
  out.best_iteration = -1;
  out.cost_history.clear();
  out.cost_history.reserve(static_cast<size_t>(params_.iterations));
  out.valid = false;
  out.seed_valid = false;
  out.cost = out.seed_cost = std::numeric_limits<double>::quiet_NaN();
  out.trajectory = seed;
  if (RejectSeed(seed, cost, &out)) return;

  const int max_rollouts = params_.rollouts + params_.reused_rollouts + 1;
  ws.Prepare(num_joints(), params_.waypoints, max_rollouts, params_.reused_rollouts,
             params_.iterations);
  ws.rng_.seed(out.rng_seed);
  if (!StartFromSeed(seed, cost, ws, s, &out)) return;

  // A stationary cost gives the kept rollouts the costs they were stored with: no re-costing.
  s.recost = params_.recost_reused && !cost.IsStationary();
  const int cap = std::min(params_.iterations, termination.max_iterations);
  int it = 0;
  for (; it < cap; ++it) {
    const Termination::Reason reason = termination.Check(it);
    if (reason != Termination::Reason::kContinue) {
      s.stop = reason;
      break;
    }
    if (!Iterate(it, cost, termination, ws, s, &out)) break;
    if (params_.convergence_tolerance > 0.0 &&
        s.calm_iterations >= params_.convergence_iterations) {
      s.converged = true;
      ++it;
      break;
    }
  }
  Conclude(it, ws, s, &out);
}

}  // namespace foresight::planning
