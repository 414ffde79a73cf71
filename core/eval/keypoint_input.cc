#include "core/eval/keypoint_input.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>
#include <stdexcept>

namespace foresight::eval {
namespace {

[[noreturn]] void Invalid(const std::string& what) { throw std::invalid_argument(what); }

// The q-quantile of `values` (sorted copy, nearest rank).
double Quantile(std::vector<double> values, double q) {
  std::sort(values.begin(), values.end());
  const double rank = q * static_cast<double>(values.size() - 1);
  return values[static_cast<std::size_t>(std::lround(rank))];
}

// The hand tip of a person `scale` times the model's size in posture q (lengths scaled about the
// pelvis, as motion::HumanModel::PointPositions), world frame.
Eigen::Vector3d HandOf(const motion::HumanModel& human, const Eigen::Ref<const Eigen::VectorXd>& q,
                       double scale) {
  const Eigen::Vector3d pelvis = q.head<3>();
  return pelvis + scale * (human.HandPosition(q) - pelvis);
}

}  // namespace

void ValidateKeypointInputParams(const KeypointInputParams& p) {
  if (motion::BuiltinJointSet(p.joint_set) == nullptr) {
    std::string known;
    for (const std::string& n : motion::BuiltinJointSetNames()) {
      known += (known.empty() ? "" : ", ") + n;
    }
    Invalid("keypoint input: unknown joint set '" + p.joint_set + "' (known: " + known + ")");
  }
  auto fail = [](const char* field, double value, const char* range) {
    std::ostringstream msg;
    msg << "keypoint input: " << field << " " << value << " must be " << range;
    Invalid(msg.str());
  };
  if (!(p.noise_sd >= 0.0 && p.noise_sd <= 1.0)) fail("noise sd", p.noise_sd, "in [0, 1] m");
  if (!(p.dropout >= 0.0 && p.dropout < 1.0)) fail("dropout", p.dropout, "in [0, 1)");
  motion::ValidateKeypointFitParams(p.fit);
  if (!(p.body_scale >= p.fit.min_body_scale && p.body_scale <= p.fit.max_body_scale)) {
    std::ostringstream range;
    range << "in [" << p.fit.min_body_scale << ", " << p.fit.max_body_scale << "]";
    fail("body scale", p.body_scale, range.str().c_str());
  }
}

KeypointTrajectory FitThroughKeypoints(const motion::HumanModel& human,
                                       const motion::Trajectory& truth,
                                       const KeypointInputParams& params, double frame_period,
                                       std::uint64_t stream) {
  ValidateKeypointInputParams(params);
  const motion::JointSet& set = *motion::BuiltinJointSet(params.joint_set);
  std::seed_seq seq{static_cast<std::uint32_t>(params.seed),
                    static_cast<std::uint32_t>(params.seed >> 32),
                    static_cast<std::uint32_t>(stream), static_cast<std::uint32_t>(stream >> 32)};
  std::mt19937_64 rng(seq);
  motion::KeypointFitter fitter(
      human, set, params.fit,
      params.estimate_body_scale ? std::nullopt : std::optional<double>(params.body_scale));

  KeypointTrajectory out;
  out.fitted = truth;
  out.accepted.assign(static_cast<std::size_t>(truth.size()), false);
  out.angle_error.resize(motion::kHumanDof, truth.size());
  int accepted = 0;
  int first_accepted = -1;
  for (int i = 0; i < truth.size(); ++i) {
    motion::KeypointFrame frame =
        motion::RenderKeypoints(human, set, truth.q.col(i), params.body_scale);
    motion::PerturbKeypoints(params.noise_sd, params.dropout, rng, &frame);
    const double time_s = truth.timed ? truth.time(i) - truth.time(0) : i * frame_period;
    const motion::KeypointFitResult fit = fitter.Fit(time_s, frame);
    if (fit.status != motion::KeypointFitStatus::kFitted) {
      if (i > 0) out.fitted.q.col(i) = out.fitted.q.col(i - 1);
      continue;
    }
    out.accepted[static_cast<std::size_t>(i)] = true;
    if (first_accepted < 0) first_accepted = i;
    out.fitted.q.col(i) = fit.q;
    out.cold_starts += fit.cold_start;
    for (int d = 0; d < motion::kHumanDof; ++d) {
      out.angle_error(d, accepted) =
          motion::IsAngleDof(d) ? std::remainder(fit.q(d) - truth.q(d, i), 2.0 * M_PI) : 0.0;
    }
    out.hand_error.push_back(
        (HandOf(human, fit.q, fit.body_scale) - HandOf(human, truth.q.col(i), params.body_scale))
            .norm());
    out.residual.push_back(fit.residual_rms);
    ++accepted;
  }
  out.angle_error.conservativeResize(Eigen::NoChange, accepted);
  // Postures before the first accepted fit take it (the classifier skips them anyway).
  for (int i = 0; i < first_accepted; ++i) out.fitted.q.col(i) = out.fitted.q.col(first_accepted);
  out.body_scale = fitter.body_scale();
  return out;
}

motion::MotionLibrary FitLibraryThroughKeypoints(const motion::MotionLibrary& library,
                                                 const KeypointInputParams& params,
                                                 double frame_period,
                                                 std::vector<KeypointTrajectory>* fits) {
  const motion::HumanModel human;
  motion::MotionLibrary out = library;
  std::uint64_t stream = 0;
  for (motion::MotionClass& c : out.classes) {
    for (motion::Trajectory& t : c.trajectories) {
      KeypointTrajectory fit = FitThroughKeypoints(human, t, params, frame_period, stream++);
      std::vector<Eigen::Index> kept;
      for (std::size_t i = 0; i < fit.accepted.size(); ++i) {
        if (fit.accepted[i]) kept.push_back(static_cast<Eigen::Index>(i));
      }
      if (kept.size() < 2) {
        Invalid(t.source + ": fewer than 2 postures fitted through keypoints");
      }
      motion::Trajectory fitted;
      fitted.timed = t.timed;
      fitted.source = t.source;
      fitted.time.resize(static_cast<Eigen::Index>(kept.size()));
      fitted.q.resize(motion::kHumanDof, static_cast<Eigen::Index>(kept.size()));
      for (std::size_t k = 0; k < kept.size(); ++k) {
        fitted.time(static_cast<Eigen::Index>(k)) = t.time(kept[k]);
        fitted.q.col(static_cast<Eigen::Index>(k)) = fit.fitted.q.col(kept[k]);
      }
      t = std::move(fitted);
      if (fits != nullptr) fits->push_back(std::move(fit));
    }
  }
  return out;
}

KeypointFitSummary SummariseKeypointFits(const std::vector<KeypointTrajectory>& trajectories,
                                         const KeypointInputParams& params) {
  if (trajectories.empty()) Invalid("no keypoint trajectories to summarise");
  KeypointFitSummary s;
  s.params = params;
  std::vector<double> hand;
  Eigen::VectorXd sq = Eigen::VectorXd::Zero(motion::kHumanDof);
  double residual = 0.0;
  s.body_scale_min = trajectories.front().body_scale;
  s.body_scale_max = trajectories.front().body_scale;
  for (const KeypointTrajectory& t : trajectories) {
    s.frames += static_cast<int>(t.accepted.size());
    s.accepted += static_cast<int>(t.hand_error.size());
    s.cold_starts += t.cold_starts;
    sq += t.angle_error.rowwise().squaredNorm();
    hand.insert(hand.end(), t.hand_error.begin(), t.hand_error.end());
    for (const double r : t.residual) residual += r;
    s.body_scale_min = std::min(s.body_scale_min, t.body_scale);
    s.body_scale_max = std::max(s.body_scale_max, t.body_scale);
  }
  if (s.accepted == 0) return s;
  const double n = s.accepted;
  int angles = 0;
  for (int d = 0; d < motion::kHumanDof; ++d) angles += motion::IsAngleDof(d);
  s.angle_rms_per_dof = (sq / n).cwiseSqrt();
  s.angle_rms = std::sqrt(sq.sum() / (n * angles));
  double hand_sq = 0.0;
  for (const double h : hand) hand_sq += h * h;
  s.hand_rms = std::sqrt(hand_sq / n);
  s.hand_p50 = Quantile(hand, 0.5);
  s.hand_p95 = Quantile(hand, 0.95);
  s.hand_max = *std::max_element(hand.begin(), hand.end());
  s.residual_mean = residual / n;
  return s;
}

}  // namespace foresight::eval
