#include "core/motion/synth.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include "core/common/demand.h"
#include "core/motion/human_model.h"

namespace foresight::motion {
namespace {

namespace fs = std::filesystem;

constexpr int kRowsPerCompoundTrajectory = 100;

// Uniform and normal draws computed from the raw 64-bit output, so a seed gives the same library
// with every standard library (std::normal_distribution's algorithm is implementation-defined).
class Random {
 public:
  explicit Random(std::uint64_t seed) : gen_(seed) {}
  double Uniform() { return static_cast<double>(gen_() >> 11) * 0x1.0p-53; }  // [0, 1)
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  double Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    const double radius = std::sqrt(-2.0 * std::log(u1));
    spare_ = radius * std::sin(2.0 * M_PI * u2);
    has_spare_ = true;
    return radius * std::cos(2.0 * M_PI * u2);
  }

 private:
  std::mt19937_64 gen_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

constexpr int kDofPelvisX = static_cast<int>(HumanDof::kPelvisTransX);
constexpr int kDofPelvisY = static_cast<int>(HumanDof::kPelvisTransY);
constexpr int kDofPelvisZ = static_cast<int>(HumanDof::kPelvisTransZ);
constexpr int kDofYaw = static_cast<int>(HumanDof::kPelvisRotZ);
constexpr int kDofTorsoX = static_cast<int>(HumanDof::kTorsoX);
constexpr int kDofTorsoY = static_cast<int>(HumanDof::kTorsoY);
constexpr int kDofTorsoZ = static_cast<int>(HumanDof::kTorsoZ);
constexpr int kDofShoulderX = static_cast<int>(HumanDof::kShoulderX);
constexpr int kDofShoulderZ = static_cast<int>(HumanDof::kShoulderZ);
constexpr int kDofShoulderY = static_cast<int>(HumanDof::kShoulderY);
constexpr int kDofArmTrans = static_cast<int>(HumanDof::kArmTrans);
constexpr int kDofElbow = static_cast<int>(HumanDof::kElbowZ);

// The DoFs the goal-posture IK moves; TorsoZ is derived (TorsoX * TorsoY, as in the recordings).
constexpr int kIkDof = 11;
constexpr std::array<int, kIkDof> kIkToQ = {
    kDofPelvisX,   kDofPelvisY,   kDofPelvisZ,   kDofYaw,      kDofTorsoX, kDofTorsoY,
    kDofShoulderX, kDofShoulderZ, kDofShoulderY, kDofArmTrans, kDofElbow};

void Require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("SynthParams: " + what);
}

std::string Num(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

void ValidateParams(const SynthParams& p) {
  Require(p.classes >= 2 && p.classes <= 64,
          "classes = " + std::to_string(p.classes) + " must be within 2..64");
  Require(p.per_class >= 1 && p.per_class <= 100000,
          "per_class = " + std::to_string(p.per_class) + " must be within 1..100000");
  Require(std::isfinite(p.frame_rate_hz) && p.frame_rate_hz >= 5.0 && p.frame_rate_hz <= 1000.0,
          "frame_rate_hz = " + Num(p.frame_rate_hz) + " must be within 5..1000");
  Require(std::isfinite(p.sensor_rate_hz) && p.sensor_rate_hz >= 1.0 && p.sensor_rate_hz <= 1000.0,
          "sensor_rate_hz = " + Num(p.sensor_rate_hz) + " must be within 1..1000");
  Require(std::isfinite(p.frame_jitter_s) && p.frame_jitter_s >= 0.0 &&
              p.frame_jitter_s <= 0.5 / p.frame_rate_hz,
          "frame_jitter_s = " + Num(p.frame_jitter_s) + " must be within 0..0.5 / frame_rate_hz");
  Require(std::isfinite(p.min_duration_s) && std::isfinite(p.max_duration_s) &&
              std::isfinite(p.median_duration_s) && p.min_duration_s >= 0.5 &&
              p.min_duration_s <= p.median_duration_s && p.median_duration_s <= p.max_duration_s &&
              p.max_duration_s <= 60.0,
          "durations must satisfy 0.5 <= min_duration_s (" + Num(p.min_duration_s) +
              ") <= median_duration_s (" + Num(p.median_duration_s) + ") <= max_duration_s (" +
              Num(p.max_duration_s) + ") <= 60");
  Require(std::isfinite(p.duration_log_sd) && p.duration_log_sd >= 0.0 && p.duration_log_sd <= 2.0,
          "duration_log_sd = " + Num(p.duration_log_sd) + " must be within 0..2");
  Require(std::isfinite(p.slow_fraction) && p.slow_fraction >= 0.0 && p.slow_fraction <= 1.0,
          "slow_fraction = " + Num(p.slow_fraction) + " must be within 0..1");
  Require(std::isfinite(p.max_rest_prefix_s) && p.max_rest_prefix_s >= 0.0 &&
              p.max_rest_prefix_s <= 0.4 * p.min_duration_s,
          "max_rest_prefix_s = " + Num(p.max_rest_prefix_s) +
              " must be within 0..0.4 * min_duration_s");
  Require(
      std::isfinite(p.table_height) && p.table_height >= 0.35 && p.table_height <= 0.95,
      "table_height = " + Num(p.table_height) + " m must be within 0.35..0.95 (recording frame)");
  Require(std::isfinite(p.reach_near) && std::isfinite(p.reach_far) && p.reach_near >= 0.3 &&
              p.reach_near <= p.reach_far && p.reach_far <= 0.95,
          "reach must satisfy 0.3 <= reach_near (" + Num(p.reach_near) + ") <= reach_far (" +
              Num(p.reach_far) + ") <= 0.95 m");
  Require(std::isfinite(p.reach_right) && std::isfinite(p.reach_left) && p.reach_right >= -0.7 &&
              p.reach_right <= p.reach_left && p.reach_left <= 0.45,
          "lateral reach must satisfy -0.7 <= reach_right (" + Num(p.reach_right) +
              ") <= reach_left (" + Num(p.reach_left) + ") <= 0.45 m");
  Require(std::isfinite(p.min_peak_share) && std::isfinite(p.max_peak_share) &&
              p.min_peak_share >= 0.1 && p.min_peak_share <= p.max_peak_share &&
              p.max_peak_share <= 0.9,
          "peak shares must satisfy 0.1 <= min_peak_share (" + Num(p.min_peak_share) +
              ") <= max_peak_share (" + Num(p.max_peak_share) + ") <= 0.9");
  Require(std::isfinite(p.goal_jitter) && p.goal_jitter >= 0.0 && p.goal_jitter <= 0.1,
          "goal_jitter = " + Num(p.goal_jitter) + " must be within 0..0.1 m");
  Require(std::isfinite(p.noise_scale) && p.noise_scale >= 0.0 && p.noise_scale <= 10.0,
          "noise_scale = " + Num(p.noise_scale) + " must be within 0..10");
  const auto& ranges = SynthDofRanges();
  for (int d = 0; d < kHumanDof; ++d) {
    const std::string name(HumanDofNames()[d]);
    Require(std::isfinite(p.rest_mean[d]) && p.rest_mean[d] >= ranges[d].first &&
                p.rest_mean[d] <= ranges[d].second,
            "rest_mean[" + name + "] = " + Num(p.rest_mean[d]) + " must be within " +
                Num(ranges[d].first) + ".." + Num(ranges[d].second));
    Require(std::isfinite(p.rest_sd[d]) && p.rest_sd[d] >= 0.0 &&
                p.rest_sd[d] <= ranges[d].second - ranges[d].first,
            "rest_sd[" + name + "] = " + Num(p.rest_sd[d]) + " must be within 0..range width");
    Require(
        std::isfinite(p.sensor_noise_sd[d]) && p.sensor_noise_sd[d] >= 0.0 &&
            p.sensor_noise_sd[d] <= 0.1,
        "sensor_noise_sd[" + name + "] = " + Num(p.sensor_noise_sd[d]) + " must be within 0..0.1");
  }
}

// Movement progress 0 -> 1 over x in [0, 1] with a gamma-shaped speed v(x) ~ x^a exp(-a x / xp):
// it starts from rest (zero speed and acceleration), peaks at x = xp and is still moving at
// x = 1, as the recordings are (they stop when the hand arrives). Tabulated and evaluated by
// cubic Hermite interpolation, so position and speed are continuous.
class SpeedProfile {
 public:
  SpeedProfile(double a, double xp) : a_(a), k_(a / xp) {
    v_[0] = 0.0;
    s_[0] = 0.0;
    for (int i = 1; i <= kIntervals; ++i) {
      const double x0 = static_cast<double>(i - 1) / kIntervals;
      const double x1 = static_cast<double>(i) / kIntervals;
      v_[i] = Speed(x1);
      // Simpson on [x0, x1].
      s_[i] = s_[i - 1] + (x1 - x0) / 6.0 * (v_[i - 1] + 4.0 * Speed(0.5 * (x0 + x1)) + v_[i]);
    }
    const double total = s_[kIntervals];
    for (int i = 0; i <= kIntervals; ++i) {
      s_[i] /= total;
      v_[i] /= total;
    }
  }
  double operator()(double x) const {
    x = std::clamp(x, 0.0, 1.0);
    const int i = std::min(kIntervals - 1, static_cast<int>(x * kIntervals));
    const double h = 1.0 / kIntervals;
    const double t = (x - i * h) / h;
    const double t2 = t * t;
    const double t3 = t2 * t;
    return (2 * t3 - 3 * t2 + 1) * s_[i] + (t3 - 2 * t2 + t) * h * v_[i] +
           (-2 * t3 + 3 * t2) * s_[i + 1] + (t3 - t2) * h * v_[i + 1];
  }

 private:
  static constexpr int kIntervals = 128;
  double Speed(double x) const { return std::pow(x, a_) * std::exp(-k_ * x); }
  double a_;
  double k_;
  std::array<double, kIntervals + 1> s_{};
  std::array<double, kIntervals + 1> v_{};
};

// A bump 0 -> 1 -> 0 over [0, 1], with zero first and second derivatives at both ends.
double Bump(double w) {
  const double a = w * (1.0 - w);
  return 64.0 * a * a * a;
}

double Clamp01(double x) { return std::clamp(x, 0.0, 1.0); }

// World horizontal frame of the nominal rest pelvis.
struct StandFrame {
  Eigen::Vector2d origin;
  Eigen::Vector2d forward;
  Eigen::Vector2d left;
};

StandFrame StandFrameOf(double x, double y, double yaw) {
  StandFrame f;
  f.origin = Eigen::Vector2d(x, y);
  f.forward = Eigen::Vector2d(std::cos(yaw), std::sin(yaw));
  f.left = Eigen::Vector2d(-std::sin(yaw), std::cos(yaw));
  return f;
}

Eigen::VectorXd IkToQ(const Eigen::Ref<const Eigen::VectorXd>& v) {
  Eigen::VectorXd q(kHumanDof);
  for (int i = 0; i < kIkDof; ++i) q(kIkToQ[i]) = v(i);
  q(kDofTorsoZ) = q(kDofTorsoX) * q(kDofTorsoY);
  return q;
}

// Goal-posture IK: minimises |hand(q) - target|^2 / hand_tol^2 + sum(((v - pref) / scale)^2)
// over the kIkDof DoFs within [lo, hi] by projected Levenberg-Marquardt. Returns the posture;
// `hand_error` receives the remaining hand distance, m.
Eigen::VectorXd SolveGoalPosture(const HumanModel& model, const Eigen::Vector3d& target,
                                 const Eigen::VectorXd& pref, const Eigen::VectorXd& scale,
                                 const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                                 double* hand_error) {
  constexpr double kHandTol = 0.002;
  constexpr int kResiduals = 3 + kIkDof;
  auto residual = [&](const Eigen::VectorXd& v) {
    Eigen::VectorXd r(kResiduals);
    r.head<3>() = (model.HandPosition(IkToQ(v)) - target) / kHandTol;
    r.tail(kIkDof) = (v - pref).cwiseQuotient(scale);
    return r;
  };
  Eigen::VectorXd v = pref.cwiseMax(lo).cwiseMin(hi);
  Eigen::VectorXd r = residual(v);
  double cost = r.squaredNorm();
  double lambda = 1e-3;
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(kResiduals, kIkDof);
  constexpr int kMaxIterations = 100;
  bool converged = false;
  for (int iter = 0; iter < kMaxIterations && !converged; ++iter) {
    constexpr double kH = 1e-6;
    for (int i = 0; i < kIkDof; ++i) {
      Eigen::VectorXd vp = v;
      Eigen::VectorXd vm = v;
      vp(i) += kH;
      vm(i) -= kH;
      const Eigen::Vector3d dh =
          (model.HandPosition(IkToQ(vp)) - model.HandPosition(IkToQ(vm))) / (2.0 * kH);
      J.block<3, 1>(0, i) = dh / kHandTol;
      J(3 + i, i) = 1.0 / scale(i);
    }
    const Eigen::MatrixXd JtJ = J.transpose() * J;
    const Eigen::VectorXd g = J.transpose() * r;
    bool improved = false;
    for (int attempt = 0; attempt < 12 && !improved; ++attempt) {
      Eigen::MatrixXd A = JtJ;
      A.diagonal() += lambda * (JtJ.diagonal().array() + 1e-9).matrix();
      const Eigen::VectorXd step = A.ldlt().solve(-g);
      const Eigen::VectorXd v_new = (v + step).cwiseMax(lo).cwiseMin(hi);
      const Eigen::VectorXd r_new = residual(v_new);
      const double cost_new = r_new.squaredNorm();
      if (cost_new < cost) {
        const double gain = cost - cost_new;
        v = v_new;
        r = r_new;
        cost = cost_new;
        lambda = std::max(1e-9, lambda * 0.3);
        improved = true;
        converged = gain < 1e-8 * (1.0 + cost);
      } else {
        lambda *= 10.0;
      }
    }
    if (!improved) break;
  }
  *hand_error = (model.HandPosition(IkToQ(v)) - target).norm();
  return IkToQ(v);
}

// The posture a person holds at rest: independent normals around rest_mean, clamped to the
// ranges (never to a class-dependent value).
Eigen::VectorXd DrawRestPosture(const SynthParams& p, Random& rng) {
  const auto& ranges = SynthDofRanges();
  Eigen::VectorXd q(kHumanDof);
  for (int d = 0; d < kHumanDof; ++d) {
    const double v = p.rest_mean[d] + p.rest_sd[d] * rng.Normal();
    q(d) = std::clamp(v, ranges[d].first, ranges[d].second);
  }
  q(kDofTorsoZ) = q(kDofTorsoX) * q(kDofTorsoY);
  return q;
}

double DrawDuration(const SynthParams& p, Random& rng) {
  const double slow_lo = std::clamp(2.2, p.min_duration_s, p.max_duration_s);
  if (rng.Uniform() < p.slow_fraction) return rng.Uniform(slow_lo, p.max_duration_s);
  for (int attempt = 0; attempt < 100; ++attempt) {
    const double d = p.median_duration_s * std::exp(p.duration_log_sd * rng.Normal());
    if (d >= p.min_duration_s && d <= p.max_duration_s) return d;
  }
  return p.median_duration_s;
}

// One reaching motion from a fresh rest posture to `goal_W` (the class goal, jittered here).
Trajectory SynthesizeMotion(const SynthParams& p, const HumanModel& model,
                            const Eigen::Vector3d& class_goal_W, Random& rng) {
  const auto& ranges = SynthDofRanges();
  const Eigen::VectorXd q0 = DrawRestPosture(p, rng);

  // The goal posture: a small IK toward a jittered goal with a randomised posture preference
  // (pelvis turn and shift, torso lean, humeral rotation, elbow flexion, arm stretch).
  const Eigen::Vector3d goal_W =
      class_goal_W + Eigen::Vector3d(p.goal_jitter * rng.Normal(), p.goal_jitter * rng.Normal(),
                                     p.goal_jitter / 3.0 * rng.Normal());
  // The goal as seen from the nominal stance at the table. People end a reach in a similar
  // place relative to the table whatever spot they started from: the final pelvis (position and
  // yaw) settles a random share of the way from the start towards the nominal stance.
  const StandFrame nominal =
      StandFrameOf(p.rest_mean[kDofPelvisX], p.rest_mean[kDofPelvisY], p.rest_mean[kDofYaw]);
  const Eigen::Vector2d to_goal = goal_W.head<2>() - nominal.origin;
  const double ahead = to_goal.dot(nominal.forward);
  const double lateral = to_goal.dot(nominal.left);
  // Bearing of the goal from the right shoulder (about 0.24 m right of the pelvis axis).
  const double bearing = std::atan2(lateral + 0.24, std::max(0.1, ahead));
  const double far = Clamp01((ahead - 0.45) / 0.4);
  const double settle = rng.Uniform(0.4, 0.8);

  Eigen::VectorXd pref(kIkDof);
  Eigen::VectorXd scale(kIkDof);
  const double shift = rng.Uniform(0.1, 0.5) * std::max(0.0, ahead - 0.45);
  const Eigen::Vector2d base_xy =
      q0.head<2>() + settle * (nominal.origin - Eigen::Vector2d(q0.head<2>()));
  pref(0) = base_xy.x() + shift * nominal.forward.x();
  pref(1) = base_xy.y() + shift * nominal.forward.y();
  pref(2) = q0(kDofPelvisZ) - 0.005 - rng.Uniform(0.0, 0.07) * far;
  pref(3) = q0(kDofYaw) + settle * (p.rest_mean[kDofYaw] - q0(kDofYaw)) + rng.Uniform(0.25, 0.45) +
            rng.Uniform(0.45, 0.65) * bearing;
  pref(4) = rng.Uniform(0.1, 0.22);
  pref(5) = rng.Uniform(0.05, 0.15);
  pref(6) = q0(kDofShoulderX);
  pref(7) = 0.4;
  pref(8) = rng.Uniform(-0.2, 0.3);
  pref(9) = rng.Uniform(0.095, 0.125);
  pref(10) = rng.Uniform(0.28, 0.5);
  scale << 0.03, 0.03, 0.01, 0.08, 0.05, 0.05, 1.0, 1.0, 0.15, 0.01, 0.1;
  Eigen::VectorXd lo(kIkDof);
  Eigen::VectorXd hi(kIkDof);
  for (int i = 0; i < kIkDof; ++i) {
    const auto& [a, b] = ranges[kIkToQ[i]];
    lo(i) = a + 0.03 * (b - a);
    hi(i) = b - 0.03 * (b - a);
    pref(i) = std::clamp(pref(i), lo(i), hi(i));
  }
  double hand_error = 0.0;
  const Eigen::VectorXd q1 = SolveGoalPosture(model, goal_W, pref, scale, lo, hi, &hand_error);
  if (hand_error > 0.01) {
    std::ostringstream s;
    s << "SynthParams: the arm cannot reach the goal (" << goal_W.transpose() << ") m within 1 cm ("
      << hand_error << " m short); bring the table area (reach_*, table_height) nearer";
    throw std::invalid_argument(s.str());
  }

  // Timing: a rest prefix, then the movement, whose speed peaks early and which stops as the
  // hand arrives, still moving (like the recordings). The trunk and the humeral rotation
  // (rShoulderY) lag the arm.
  const double duration = DrawDuration(p, rng);
  const double rest = rng.Uniform(0.0, p.max_rest_prefix_s);
  const double move = duration - rest;
  FORESIGHT_DEMAND(move > 0.1);
  const SpeedProfile profile(rng.Uniform(1.5, 2.3),
                             rng.Uniform(p.min_peak_share, p.max_peak_share));
  const double onset_humeral = rng.Uniform(0.0, 0.2);
  const double onset_trunk = rng.Uniform(0.1, 0.4);
  const double elbow_bump = rng.Uniform(0.1, 0.45);
  const double lift_bump = rng.Uniform(0.05, 0.2);
  // Slow postural sway of pelvis and torso.
  std::array<double, 3> sway_amp = {rng.Uniform(0.0, 0.006), rng.Uniform(0.0, 0.006),
                                    rng.Uniform(0.0, 0.01)};
  std::array<double, 3> sway_freq = {rng.Uniform(0.15, 0.5), rng.Uniform(0.15, 0.5),
                                     rng.Uniform(0.15, 0.5)};
  std::array<double, 3> sway_phase = {rng.Uniform(0.0, 2.0 * M_PI), rng.Uniform(0.0, 2.0 * M_PI),
                                      rng.Uniform(0.0, 2.0 * M_PI)};

  // Progress 0 -> 1 of a DoF group that starts at movement fraction `onset`.
  auto progress = [&](double u, double onset) { return profile((u - onset) / (1.0 - onset)); };
  auto smooth = [&](double t) {
    const double u = (t - rest) / move;
    const double s_arm = progress(u, 0.0);
    const double s_humeral = progress(u, onset_humeral);
    const double s_trunk = progress(u, onset_trunk);
    Eigen::VectorXd q(kHumanDof);
    for (int d = 0; d < kHumanDof; ++d) {
      const double s = d <= kDofTorsoZ ? s_trunk : (d == kDofShoulderY ? s_humeral : s_arm);
      q(d) = q0(d) + s * (q1(d) - q0(d));
    }
    // Mid-reach elbow flexion and arm lift (the hand rises over the table, then settles).
    const double bump = Bump(s_arm);
    q(kDofElbow) += elbow_bump * bump;
    q(kDofShoulderX) -= lift_bump * bump;
    q(kDofPelvisX) += sway_amp[0] * std::sin(2.0 * M_PI * sway_freq[0] * t + sway_phase[0]);
    q(kDofPelvisY) += sway_amp[1] * std::sin(2.0 * M_PI * sway_freq[1] * t + sway_phase[1]);
    q(kDofTorsoX) += sway_amp[2] * std::sin(2.0 * M_PI * sway_freq[2] * t + sway_phase[2]);
    q(kDofTorsoZ) = q(kDofTorsoX) * q(kDofTorsoY);
    return q;
  };

  // Sensor: skeleton updates at sensor_rate_hz with correlated noise; the recorder saves frames
  // at ~frame_rate_hz, repeating the last skeleton in between.
  constexpr double kNoiseCorrelation = 0.6;
  Eigen::VectorXd noise(kHumanDof);
  for (int d = 0; d < kHumanDof; ++d) {
    noise(d) = p.noise_scale * p.sensor_noise_sd[d] * rng.Normal();
  }
  auto measure = [&](double t) {
    Eigen::VectorXd q = smooth(t) + noise;
    for (int d = 0; d < kHumanDof; ++d) q(d) = std::clamp(q(d), ranges[d].first, ranges[d].second);
    const double c = std::sqrt(1.0 - kNoiseCorrelation * kNoiseCorrelation);
    for (int d = 0; d < kHumanDof; ++d) {
      noise(d) =
          kNoiseCorrelation * noise(d) + c * p.noise_scale * p.sensor_noise_sd[d] * rng.Normal();
    }
    return q;
  };

  const double frame_dt = 1.0 / p.frame_rate_hz;
  std::vector<double> times = {0.0};
  while (times.back() < duration) {
    const double dt =
        std::clamp(frame_dt + p.frame_jitter_s * rng.Normal(), 0.25 * frame_dt, 2.0 * frame_dt);
    times.push_back(std::round((times.back() + dt) * 1e6) * 1e-6);
  }
  times.back() = std::min(times.back(), std::floor(p.max_duration_s * 1e6) * 1e-6);
  FORESIGHT_DEMAND(times.back() >= times[times.size() - 2]);

  Trajectory traj;
  traj.timed = true;
  traj.time =
      Eigen::Map<const Eigen::VectorXd>(times.data(), static_cast<Eigen::Index>(times.size()));
  traj.q.resize(kHumanDof, traj.time.size());
  const double sensor_dt = 1.0 / p.sensor_rate_hz;
  double sensor_t = -rng.Uniform(0.0, sensor_dt);  // time of the latest skeleton update
  Eigen::VectorXd held = measure(sensor_t);
  for (Eigen::Index i = 0; i < traj.time.size(); ++i) {
    const double t = traj.time(i);
    if (p.sensor_hold) {
      while (sensor_t + sensor_dt <= t) {
        sensor_t += sensor_dt;
        held = measure(sensor_t);
      }
      traj.q.col(i) = held;
    } else {
      traj.q.col(i) = measure(t);
    }
  }
  return traj;
}

void WriteFileAtomically(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".part";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (f == nullptr) {
    throw std::runtime_error("cannot create " + tmp.string() + ": " + std::strerror(errno));
  }
  const std::size_t written = std::fwrite(text.data(), 1, text.size(), f);
  const bool write_ok = written == text.size() && std::fflush(f) == 0;
  const int saved_errno = errno;
  const bool close_ok = std::fclose(f) == 0;
  if (!write_ok || !close_ok) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw std::runtime_error("cannot write " + tmp.string() + ": " +
                             std::strerror(write_ok ? errno : saved_errno));
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec)
    throw std::runtime_error("cannot rename " + tmp.string() + " to " + path.string() + ": " +
                             ec.message());
}

void AppendF(std::string* out, const char* fmt, double v) {
  char buf[64];
  const int n = std::snprintf(buf, sizeof(buf), fmt, v);
  FORESIGHT_DEMAND(n > 0 && n < static_cast<int>(sizeof(buf)));
  out->append(buf, static_cast<std::size_t>(n));
}

std::string MarkerText(const MotionLibrary& lib, const std::string& layout) {
  std::ostringstream s;
  s << "SYNTHETIC motion library: generated by `foresight synth` (core/motion/synth.cc), not\n"
       "recorded from people. Human-like right-hand reaching motions of the 12-DoF human model\n"
       "from a rest posture to goals on a table; use real recordings to evaluate a method.\n"
    << "layout: " << layout << "\n"
    << "classes: " << lib.classes.size() << "\n"
    << "motions: " << lib.total_trajectories() << "\n"
    << "origin: " << (lib.path.empty() ? "unknown" : lib.path) << "\n";
  return s.str();
}

// Replaces `final_dir` by the directory `fill` writes into a temporary sibling.
template <typename Fill>
void WriteDirectory(const fs::path& final_dir, Fill fill) {
  std::error_code ec;
  if (fs::exists(final_dir, ec)) {
    if (!fs::is_directory(final_dir, ec)) {
      throw std::runtime_error(final_dir.string() + " exists and is not a directory");
    }
    if (!fs::is_empty(final_dir, ec) && !fs::exists(final_dir / "SYNTHETIC", ec)) {
      throw std::runtime_error(final_dir.string() +
                               " exists and is not a synthetic library (no SYNTHETIC file); "
                               "refusing to replace it");
    }
  }
  const fs::path tmp = final_dir.parent_path() / ("." + final_dir.filename().string() + ".tmp");
  const fs::path old = final_dir.parent_path() / ("." + final_dir.filename().string() + ".old");
  fs::remove_all(tmp, ec);
  fs::remove_all(old, ec);
  fs::create_directories(tmp, ec);
  if (ec) throw std::runtime_error("cannot create directory " + tmp.string() + ": " + ec.message());
  try {
    fill(tmp);
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  if (fs::exists(final_dir, ec)) {
    fs::rename(final_dir, old, ec);
    if (ec) {
      throw std::runtime_error("cannot move the previous " + final_dir.string() +
                               " aside: " + ec.message());
    }
  }
  fs::rename(tmp, final_dir, ec);
  if (ec)
    throw std::runtime_error("cannot rename " + tmp.string() + " to " + final_dir.string() + ": " +
                             ec.message());
  fs::remove_all(old, ec);
}

}  // namespace

const std::array<std::pair<double, double>, kHumanDof>& SynthDofRanges() {
  static const std::array<std::pair<double, double>, kHumanDof> kRanges = {{
      {-0.39, -0.02},   // PelvisTransX, m (iros8 -0.385..-0.023)
      {-2.14, -1.61},   // PelvisTransY, m (-2.139..-1.612)
      {0.65, 0.785},    // PelvisTransZ, m (0.655..0.781)
      {0.98, 2.50},     // PelvisRotZ (0.985..2.492)
      {-0.06, 0.34},    // TorsoX (-0.056..0.335)
      {-0.075, 0.23},   // TorsoY (-0.071..0.225)
      {-0.005, 0.052},  // TorsoZ (-0.004..0.051)
      {0.555, 1.72},    // rShoulderX (0.558..1.715)
      {-0.43, 0.93},    // rShoulderZ (-0.425..0.930)
      {-1.95, 0.69},    // rShoulderY (-1.946..0.686)
      {0.07, 0.13},     // rArmTrans, m (the model's data range)
      {0.07, 1.10},     // rElbowZ (0.071..1.096)
  }};
  return kRanges;
}

std::vector<Eigen::Vector3d> SynthGoals(const SynthParams& params) {
  ValidateParams(params);
  const int rows = std::max(1, static_cast<int>(std::lround(std::sqrt(params.classes / 2.0))));
  const int cols = (params.classes + rows - 1) / rows;
  const StandFrame stand = StandFrameOf(params.rest_mean[kDofPelvisX],
                                        params.rest_mean[kDofPelvisY], params.rest_mean[kDofYaw]);
  std::vector<Eigen::Vector3d> goals;
  for (int k = 0; k < params.classes; ++k) {
    const int r = k / cols;
    const int in_row = std::min(cols, params.classes - r * cols);
    const int c = k % cols;
    const double ahead =
        rows == 1 ? 0.5 * (params.reach_near + params.reach_far)
                  : params.reach_near + (params.reach_far - params.reach_near) * r / (rows - 1);
    const double lateral =
        in_row == 1
            ? 0.5 * (params.reach_right + params.reach_left)
            : params.reach_right + (params.reach_left - params.reach_right) * c / (in_row - 1);
    const Eigen::Vector2d xy = stand.origin + ahead * stand.forward + lateral * stand.left;
    goals.emplace_back(xy.x(), xy.y(), params.table_height);
  }
  return goals;
}

std::string DescribeSynthParams(const SynthParams& p) {
  std::ostringstream s;
  s.precision(10);
  s << "seed=" << p.seed << " classes=" << p.classes << " per_class=" << p.per_class
    << " frame_rate_hz=" << p.frame_rate_hz << " frame_jitter_s=" << p.frame_jitter_s
    << " sensor_rate_hz=" << p.sensor_rate_hz << " sensor_hold=" << (p.sensor_hold ? 1 : 0)
    << " min_duration_s=" << p.min_duration_s << " max_duration_s=" << p.max_duration_s
    << " median_duration_s=" << p.median_duration_s << " duration_log_sd=" << p.duration_log_sd
    << " slow_fraction=" << p.slow_fraction << " max_rest_prefix_s=" << p.max_rest_prefix_s
    << " min_peak_share=" << p.min_peak_share << " max_peak_share=" << p.max_peak_share
    << " table_height=" << p.table_height << " reach_near=" << p.reach_near
    << " reach_far=" << p.reach_far << " reach_right=" << p.reach_right
    << " reach_left=" << p.reach_left << " goal_jitter=" << p.goal_jitter
    << " noise_scale=" << p.noise_scale;
  auto list = [&s](const char* name, const std::array<double, kHumanDof>& a) {
    s << " " << name << "=";
    for (int d = 0; d < kHumanDof; ++d) s << (d ? "," : "") << a[d];
  };
  list("rest_mean", p.rest_mean);
  list("rest_sd", p.rest_sd);
  list("sensor_noise_sd", p.sensor_noise_sd);
  return s.str();
}

MotionLibrary SynthesizeLibrary(const SynthParams& params) {
  const std::vector<Eigen::Vector3d> goals = SynthGoals(params);  // validates
  const HumanModel model;
  Random rng(params.seed);
  MotionLibrary lib;
  lib.synthetic = true;
  lib.path = "synthetic: " + DescribeSynthParams(params);
  const int total = params.classes * params.per_class;
  const int width = std::max(3, static_cast<int>(std::to_string(total - 1).size()));
  for (int k = 0; k < params.classes; ++k) {
    MotionClass c;
    c.name = "class_" + std::to_string(k);
    for (int j = 0; j < params.per_class; ++j) {
      Trajectory t = SynthesizeMotion(params, model, goals[k], rng);
      char name[64];
      std::snprintf(name, sizeof(name), "motion_%0*d.csv", width, k * params.per_class + j);
      t.source = name;
      c.trajectories.push_back(std::move(t));
    }
    lib.classes.push_back(std::move(c));
  }
  return lib;
}

namespace {

// Checks what WriteSyntheticLibrary and WriteSyntheticKeypointLibrary need, creates `dir` and
// returns the digits of the motion file numbers.
int PrepareWrite(const MotionLibrary& library, const std::string& dir) {
  if (library.classes.empty()) {
    throw std::invalid_argument("WriteSyntheticLibrary: the library has no class");
  }
  int total = 0;
  for (std::size_t k = 0; k < library.classes.size(); ++k) {
    const MotionClass& c = library.classes[k];
    if (c.trajectories.empty()) {
      throw std::invalid_argument("WriteSyntheticLibrary: class " + std::to_string(k) + " (" +
                                  c.name + ") has no trajectory");
    }
    for (std::size_t j = 0; j < c.trajectories.size(); ++j) {
      const Trajectory& t = c.trajectories[j];
      if (t.q.rows() != kHumanDof || t.size() < 2 || t.time.size() != t.size() || !t.timed) {
        throw std::invalid_argument(
            "WriteSyntheticLibrary: class " + std::to_string(k) + " trajectory " +
            std::to_string(j) + " (" + t.source + ") must be timed with >= 2 frames of " +
            std::to_string(kHumanDof) + " DoF (has " + std::to_string(t.q.rows()) + " x " +
            std::to_string(t.size()) + ", timed " + (t.timed ? "yes" : "no") + ")");
      }
      ++total;
    }
  }
  const fs::path root(dir);
  std::error_code ec;
  fs::create_directories(root, ec);
  if (ec || !fs::is_directory(root)) {
    throw std::runtime_error("cannot create directory " + root.string() +
                             (ec ? ": " + ec.message() : std::string(": not a directory")));
  }
  return std::max(3, static_cast<int>(std::to_string(total - 1).size()));
}

std::string MotionFileName(int width, int id) {
  char name[64];
  std::snprintf(name, sizeof(name), "motion_%0*d.csv", width, id);
  return name;
}

std::string LabelRow(int id, std::size_t k, std::size_t j, const Trajectory& t,
                     const std::string& name) {
  char row[160];
  std::snprintf(row, sizeof(row), "%d,%zu,%zu,%d,%.4f,%s", id, k, j, t.size(), t.duration(),
                name.c_str());
  return row;
}

}  // namespace

void WriteSyntheticLibrary(const MotionLibrary& library, const std::string& dir) {
  const int width = PrepareWrite(library, dir);
  const fs::path root(dir);

  WriteDirectory(root / "raw", [&](const fs::path& out) {
    std::string labels = "motion_id,class,traj_in_class,n_frames,duration_s,file\n";
    std::string header = "t,dt";
    for (const std::string_view name : HumanDofNames()) header += "," + std::string(name);
    header += "\n";
    int id = 0;
    for (std::size_t k = 0; k < library.classes.size(); ++k) {
      const MotionClass& c = library.classes[k];
      for (std::size_t j = 0; j < c.trajectories.size(); ++j, ++id) {
        const Trajectory& t = c.trajectories[j];
        const std::string name = MotionFileName(width, id);
        std::string text = header;
        text.reserve(text.size() + static_cast<std::size_t>(t.size()) * 160);
        for (int i = 0; i < t.size(); ++i) {
          AppendF(&text, "%.6f", t.time(i) - t.time(0));
          text += ',';
          AppendF(&text, "%.6f", i == 0 ? 0.0 : t.time(i) - t.time(i - 1));
          for (int d = 0; d < kHumanDof; ++d) {
            text += ',';
            AppendF(&text, "%.9g", t.q(d, i));
          }
          text += '\n';
        }
        WriteFileAtomically(out / name, text);
        labels += LabelRow(id, k, j, t, name) + "\n";
      }
    }
    WriteFileAtomically(out / "labels.csv", labels);
    WriteFileAtomically(out / "SYNTHETIC", MarkerText(library, "raw (labels.csv + motion files)"));
  });

  WriteDirectory(root / "compound", [&](const fs::path& out) {
    for (std::size_t k = 0; k < library.classes.size(); ++k) {
      std::string text;
      for (const Trajectory& t : library.classes[k].trajectories) {
        const Trajectory r = ResampleUniform(t, kRowsPerCompoundTrajectory);
        for (int i = 0; i < r.size(); ++i) {
          text += std::to_string(i);
          for (int d = 0; d < kHumanDof; ++d) {
            text += ',';
            AppendF(&text, "%.9g", r.q(d, i));
          }
          text += '\n';
        }
      }
      WriteFileAtomically(out / ("compound_" + std::to_string(k) + ".csv"), text);
    }
    WriteFileAtomically(out / "SYNTHETIC",
                        MarkerText(library, "compound (compound_<k>.csv, 100 rows per motion)"));
  });
}

void WriteSyntheticKeypointLibrary(const MotionLibrary& library, const std::string& dir,
                                   const SynthKeypointParams& params) {
  const JointSet* set = BuiltinJointSet(params.joint_set);
  if (set == nullptr) {
    throw std::invalid_argument("WriteSyntheticKeypointLibrary: unknown joint set '" +
                                params.joint_set + "'");
  }
  if (!(params.body_scale >= KeypointFitParams().min_body_scale &&
        params.body_scale <= KeypointFitParams().max_body_scale)) {
    throw std::invalid_argument("WriteSyntheticKeypointLibrary: body scale " +
                                std::to_string(params.body_scale) + " outside the fit's range");
  }
  const int width = PrepareWrite(library, dir);
  const HumanModel model;
  std::mt19937_64 rng(params.seed);
  WriteDirectory(fs::path(dir) / "keypoints", [&](const fs::path& out) {
    std::string labels = "motion_id,class,traj_in_class,n_frames,duration_s,file,joint_set\n";
    int id = 0;
    for (std::size_t k = 0; k < library.classes.size(); ++k) {
      const MotionClass& c = library.classes[k];
      for (std::size_t j = 0; j < c.trajectories.size(); ++j, ++id) {
        const Trajectory& t = c.trajectories[j];
        KeypointRecording rec;
        rec.joints = *set;
        rec.time = t.time.array() - t.time(0);
        for (int i = 0; i < t.size(); ++i) {
          rec.frames.push_back(RenderKeypoints(model, *set, t.q.col(i), params.body_scale));
          PerturbKeypoints(params.noise_sd, params.dropout, rng, &rec.frames.back());
        }
        const std::string name = MotionFileName(width, id);
        WriteFileAtomically(out / name, KeypointFileText(rec));
        labels += LabelRow(id, k, j, t, name) + "," + set->name + "\n";
      }
    }
    WriteFileAtomically(out / "labels.csv", labels);
    std::ostringstream layout;
    layout << "raw keypoints (labels.csv + " << set->name
           << " keypoint files, rendered from the motions by the human model: noise sd "
           << params.noise_sd << " m, dropout " << params.dropout << ", body scale "
           << params.body_scale << ", seed " << params.seed << ")";
    WriteFileAtomically(out / "SYNTHETIC", MarkerText(library, layout.str()));
  });
}

}  // namespace foresight::motion
