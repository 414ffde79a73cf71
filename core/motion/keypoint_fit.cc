#include "core/motion/keypoint_fit.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace foresight::motion {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kDeg = M_PI / 180.0;
// Levenberg-Marquardt damping: start, bounds and the factors it moves by.
constexpr double kInitialDamping = 1e-3;
constexpr double kMinDamping = 1e-9;
constexpr double kMaxDamping = 1e8;
// Added to the damped diagonal (relative to the summed weight): keeps the system positive
// definite along DoFs no keypoint constrains, which then stay where they were.
constexpr double kRidge = 1e-9;
// Keypoint pairs shorter than this (m, at model size) say too little about the person's size.
constexpr double kMinPairLength = 0.05;
// Variance of what nothing constrains (m^2, rad^2): a posture DoF no keypoint sees.
constexpr double kUnknownVariance = 1.0;
// The velocity of a new motion model is known to within this long of acceleration, s.
constexpr double kInitialVelocityTime = 0.1;
// A frame's keypoints spread less than this (m, RMS about their centre in the horizontal plane)
// give no heading.
constexpr double kMinHeadingSpread = 0.05;

using Matrix12d = Eigen::Matrix<double, kHumanDof, kHumanDof>;
using Vector12d = Eigen::Matrix<double, kHumanDof, 1>;

[[noreturn]] void Invalid(const std::string& what) { throw std::invalid_argument(what); }

int Dof(HumanDof d) { return static_cast<int>(d); }

// Rest posture of the cold starts: the synthetic generator's mean rest, pelvis at the origin.
Vector12d RestPosture() {
  Vector12d q;
  q << 0.0, 0.0, 0.0, 0.0, 0.065, -0.01, 0.0, 1.39, -0.10, -0.27, 0.107, 0.35;
  return q;
}

// Arm postures (rShoulderX, rShoulderZ, rShoulderY, rArmTrans, rElbowZ) the cold start tries:
// hanging and raised forward, each with the upper arm rolled three ways.
const std::vector<std::array<double, 5>>& ArmStarts() {
  static const std::vector<std::array<double, 5>> kStarts = {
      {1.39, -0.10, -0.27, 0.107, 0.35}, {1.39, -0.10, -1.85, 0.107, 0.35},
      {1.39, -0.10, 1.30, 0.107, 0.35},  {0.80, 0.70, -0.27, 0.107, 0.60},
      {0.80, 0.70, -1.85, 0.107, 0.60},  {0.80, 0.70, 1.30, 0.107, 0.60},
      {1.20, 0.30, -0.80, 0.107, 1.20},  {0.40, 0.20, -0.50, 0.107, 0.40}};
  return kStarts;
}

}  // namespace

KeypointFrame RenderKeypoints(const HumanModel& model, const JointSet& set,
                              const Eigen::Ref<const Eigen::VectorXd>& q, double scale) {
  std::vector<BodyPoint> points;
  std::vector<int> joints;
  for (std::size_t j = 0; j < set.joints.size(); ++j) {
    if (set.joints[j].landmark.empty()) continue;
    points.push_back(model.Landmark(set.joints[j].landmark));
    joints.push_back(static_cast<int>(j));
  }
  Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(points.size()));
  model.PointPositions(q, scale, points, p);
  const Eigen::Index n = static_cast<Eigen::Index>(set.joints.size());
  KeypointFrame frame{Eigen::Matrix3Xd::Zero(3, n), Eigen::VectorXd::Zero(n)};
  for (std::size_t i = 0; i < joints.size(); ++i) {
    frame.p.col(joints[i]) = p.col(static_cast<Eigen::Index>(i));
    frame.confidence(joints[i]) = 1.0;
  }
  return frame;
}

void PerturbKeypoints(double noise_sd, double dropout, std::mt19937_64& rng, KeypointFrame* frame) {
  if (!(std::isfinite(noise_sd) && noise_sd >= 0.0) || !(dropout >= 0.0 && dropout <= 1.0)) {
    std::ostringstream msg;
    msg << "PerturbKeypoints: noise sd " << noise_sd << " must be finite and >= 0, dropout "
        << dropout << " in [0, 1]";
    Invalid(msg.str());
  }
  std::normal_distribution<double> noise(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (Eigen::Index j = 0; j < frame->p.cols(); ++j) {
    for (int c = 0; c < 3; ++c) frame->p(c, j) += noise_sd * noise(rng);
    if (uniform(rng) < dropout) frame->confidence(j) = 0.0;
  }
}

const std::array<std::pair<double, double>, kHumanDof>& DefaultFitRanges() {
  static const std::array<std::pair<double, double>, kHumanDof> kRanges = {{
      {-10.0, 10.0},            // PelvisTransX, m
      {-10.0, 10.0},            // PelvisTransY, m
      {-2.5, 2.5},              // PelvisTransZ, m
      {-kInf, kInf},            // PelvisRotZ
      {-45 * kDeg, 45 * kDeg},  // TorsoX
      {-20 * kDeg, 40 * kDeg},  // TorsoY
      {-45 * kDeg, 45 * kDeg},  // TorsoZ
      {-kInf, kInf},            // rShoulderX
      {-90 * kDeg, 90 * kDeg},  // rShoulderZ
      {-kInf, kInf},            // rShoulderY
      {-0.1, 0.3},              // rArmTrans, m
      {0.0, 2.6},               // rElbowZ
  }};
  return kRanges;
}

const std::array<double, kHumanDof>& DefaultAccelerationSd() {
  static const std::array<double, kHumanDof> kSd = {
      4.5,  4.5,  4.5,   // pelvis translation, m/s^2
      30.0,              // yaw
      12.0, 12.0, 2.0,   // torso
      35.0, 38.0, 90.0,  // shoulder X, Z, Y (the roll)
      8.0,               // rArmTrans, m/s^2
      45.0};             // elbow
  return kSd;
}

void ValidateKeypointFitParams(const KeypointFitParams& p) {
  auto fail = [](const std::string& field, double value, const std::string& range) {
    std::ostringstream msg;
    msg << "KeypointFitParams: " << field << " = " << value << " must be " << range;
    Invalid(msg.str());
  };
  if (p.max_iterations < 1 || p.max_iterations > 1000) {
    fail("max_iterations", p.max_iterations, "in 1..1000");
  }
  if (!(p.tolerance > 0.0 && p.tolerance < 1.0)) fail("tolerance", p.tolerance, "in (0, 1) m");
  if (!(p.max_residual_rms > 0.0 && p.max_residual_rms <= 10.0)) {
    fail("max_residual_rms", p.max_residual_rms, "in (0, 10] m");
  }
  if (p.min_keypoints < 1 || p.min_keypoints > kMaxJointSetJoints) {
    fail("min_keypoints", p.min_keypoints, "in 1.." + std::to_string(kMaxJointSetJoints));
  }
  if (!(p.body_scale_window >= 0.0 && p.body_scale_window <= 60.0)) {
    fail("body_scale_window", p.body_scale_window, "in [0, 60] s");
  }
  if (!(p.min_body_scale >= 0.3 && p.min_body_scale <= 1.0)) {
    fail("min_body_scale", p.min_body_scale, "in [0.3, 1]");
  }
  if (!(p.max_body_scale >= 1.0 && p.max_body_scale <= 3.0)) {
    fail("max_body_scale", p.max_body_scale, "in [1, 3]");
  }
  if (!(p.keypoint_sd > 0.0 && p.keypoint_sd <= 1.0)) {
    fail("keypoint_sd", p.keypoint_sd, "in (0, 1] m");
  }
  if (!(p.max_gap > 0.0 && p.max_gap <= 60.0)) fail("max_gap", p.max_gap, "in (0, 60] s");
  for (int d = 0; d < kHumanDof; ++d) {
    const double a = p.acceleration_sd[static_cast<std::size_t>(d)];
    if (!(a > 0.0 && a <= 1e6)) {
      fail(std::string("acceleration_sd[") + std::to_string(d) + "]", a, "in (0, 1e6]");
    }
  }
  for (int d = 0; d < kHumanDof; ++d) {
    const auto [lo, hi] = p.ranges[static_cast<std::size_t>(d)];
    if (std::isnan(lo) || std::isnan(hi) || !(lo <= hi)) {
      std::ostringstream msg;
      msg << "KeypointFitParams: ranges[" << d << "] (" << HumanDofNames()[d] << ") = [" << lo
          << ", " << hi << "] must be an interval, low <= high";
      Invalid(msg.str());
    }
  }
}

const char* ToString(KeypointFitStatus status) {
  switch (status) {
    case KeypointFitStatus::kFitted:
      return "fitted";
    case KeypointFitStatus::kTooFewKeypoints:
      return "too few keypoints";
    case KeypointFitStatus::kNoPostureFits:
      return "no posture fits";
  }
  return "unknown";
}

KeypointFitter::KeypointFitter(const HumanModel& model, JointSet joints, KeypointFitParams params,
                               std::optional<double> body_scale)
    : model_(model), joints_(std::move(joints)), params_(std::move(params)) {
  ValidateJointSet(joints_);
  ValidateKeypointFitParams(params_);
  if (body_scale) {
    if (!(*body_scale >= params_.min_body_scale && *body_scale <= params_.max_body_scale)) {
      std::ostringstream msg;
      msg << "body scale " << *body_scale << " outside [" << params_.min_body_scale << ", "
          << params_.max_body_scale << "]";
      Invalid(msg.str());
    }
    scale_ = *body_scale;
    scale_settled_ = true;
  }
  landmark_of_joint_.resize(joints_.joints.size());
  is_elbow_.resize(joints_.joints.size(), false);
  for (std::size_t j = 0; j < joints_.joints.size(); ++j) {
    if (joints_.joints[j].landmark.empty()) continue;
    landmark_of_joint_[j] = model_.Landmark(joints_.joints[j].landmark);
    is_elbow_[j] = joints_.joints[j].landmark == "right_elbow";
    fitted_joint_.push_back(static_cast<int>(j));
  }
  const Eigen::Index capacity = static_cast<Eigen::Index>(fitted_joint_.size());
  points_.reserve(fitted_joint_.size());
  targets_.resize(3, capacity);
  weights_.resize(capacity);
  saved_weights_.resize(capacity);
  p_.resize(3, capacity);
  J_.resize(3 * capacity, kHumanDof);
}

int KeypointFitter::Gather(const KeypointFrame& frame) {
  const Eigen::Index n = static_cast<Eigen::Index>(joints_.joints.size());
  if (frame.p.cols() != n || frame.confidence.size() != n) {
    Invalid("keypoint frame has " + std::to_string(frame.p.cols()) + " positions and " +
            std::to_string(frame.confidence.size()) + " confidences for the " + std::to_string(n) +
            " joints of joint set " + joints_.name);
  }
  points_.clear();
  used_ = 0;
  elbow_ = -1;
  for (const int j : fitted_joint_) {
    const double c = frame.confidence(j);
    if (!(c >= 0.0 && c <= 1.0) || !frame.p.col(j).allFinite()) {
      Invalid("keypoint frame: joint '" + joints_.joints[static_cast<std::size_t>(j)].name +
              "' has a non-finite position or a confidence outside [0, 1]");
    }
    if (c <= 0.0) continue;
    if (is_elbow_[static_cast<std::size_t>(j)]) elbow_ = used_;
    points_.push_back(landmark_of_joint_[static_cast<std::size_t>(j)]);
    targets_.col(used_) = frame.p.col(j);
    weights_(used_) = c * joints_.joints[static_cast<std::size_t>(j)].weight;
    ++used_;
  }
  return used_;
}

std::optional<KeypointFitter::ScaleSums> KeypointFitter::FrameScale() const {
  // Squared distances are biased by the noise (each coordinate of a keypoint of weight w adds
  // variance sigma^2 / w), distances too but not as simply: the noise term is taken out once
  // the frame's fit says how large sigma^2 is.
  ScaleSums sums;
  for (int a = 0; a < used_; ++a) {
    for (int b = a + 1; b < used_; ++b) {
      if (points_[static_cast<std::size_t>(a)].body != points_[static_cast<std::size_t>(b)].body) {
        continue;
      }
      const double model2 =
          (points_[static_cast<std::size_t>(a)].p_B - points_[static_cast<std::size_t>(b)].p_B)
              .squaredNorm();
      if (model2 < kMinPairLength * kMinPairLength) continue;
      const double w = weights_(a) * weights_(b);
      sums.observed += w * (targets_.col(a) - targets_.col(b)).squaredNorm();
      sums.model += w * model2;
      sums.noise += w * 3.0 * (1.0 / weights_(a) + 1.0 / weights_(b));
    }
  }
  if (sums.model <= 0.0) return std::nullopt;
  return sums;
}

double KeypointFitter::PooledScale() const {
  const double lo = params_.min_body_scale;
  const double hi = params_.max_body_scale;
  return std::sqrt(std::clamp(scale_numerator_ / scale_denominator_, lo * lo, hi * hi));
}

double KeypointFitter::Cost(const HumanPosture& q, double scale) {
  auto p = p_.leftCols(used_);
  model_.PointPositions(q, scale, points_, p);
  return ((p - targets_.leftCols(used_)).colwise().squaredNorm().transpose().array() *
          weights_.head(used_).array())
      .sum();
}

KeypointFitter::Matrix12d KeypointFitter::KeypointInformation(const HumanPosture& q, double scale) {
  auto p = p_.leftCols(used_);
  auto J = J_.topRows(3 * used_);
  model_.PointJacobian(q, scale, points_, p, J);
  for (int i = 0; i < used_; ++i) {
    J.middleRows<3>(3 * static_cast<Eigen::Index>(i)) *= std::sqrt(weights_(i));
  }
  Matrix12d H;
  H.noalias() = J.transpose().lazyProduct(J);
  return H / (params_.keypoint_sd * params_.keypoint_sd);
}

KeypointFitter::Minimum KeypointFitter::Minimise(const HumanPosture& q0, double scale,
                                                 const Prior* prior) {
  Minimum best;
  best.q = q0;
  for (int d = 0; d < kHumanDof; ++d) {
    const auto [lo, hi] = params_.ranges[static_cast<std::size_t>(d)];
    best.q(d) = std::clamp(best.q(d), lo, hi);
  }
  // Objective: data_cost / keypoint_sd^2 + (q - mean)^T information (q - mean).
  const double inv_var = 1.0 / (params_.keypoint_sd * params_.keypoint_sd);
  auto objective = [&](const HumanPosture& q, double data_cost) {
    double c = data_cost * inv_var;
    if (prior != nullptr) {
      const Vector12d d = q - prior->mean;
      c += d.dot(prior->information * d);
    }
    return c;
  };
  const double total_weight = weights_.head(used_).sum();
  const double tolerance2 = params_.tolerance * params_.tolerance * total_weight;
  auto p = p_.leftCols(used_);
  auto J = J_.topRows(3 * used_);
  double damping = kInitialDamping;
  Vector12d q_try;
  bool fresh = true;  // the Jacobian at best.q is to be computed
  Matrix12d H_data;   // J^T W J of the keypoints
  Matrix12d H;        // of the objective
  Vector12d g;
  best.cost = kInf;
  while (best.iterations < params_.max_iterations) {
    if (fresh) {
      model_.PointJacobian(best.q, scale, points_, p, J);
      // Rows weighed by sqrt(w): H = J^T W J, g = J^T W r.
      g.setZero();
      best.data_cost = 0.0;
      for (int i = 0; i < used_; ++i) {
        const double w = weights_(i);
        const Eigen::Vector3d r = p.col(i) - targets_.col(i);
        auto Ji = J.middleRows<3>(3 * static_cast<Eigen::Index>(i));
        Ji *= std::sqrt(w);
        g.noalias() += std::sqrt(w) * Ji.transpose() * r;
        best.data_cost += w * r.squaredNorm();
      }
      H_data.noalias() = J.transpose().lazyProduct(J);
      H = inv_var * H_data;
      g *= inv_var;
      if (prior != nullptr) {
        H += prior->information;
        g.noalias() += prior->information * (best.q - prior->mean);
      }
      best.cost = objective(best.q, best.data_cost);
      fresh = false;
    }
    ++best.iterations;
    // Projected step: a DoF at a bound that the gradient pushes further out stays there.
    Matrix12d A = H;
    Vector12d rhs = -g;
    for (int d = 0; d < kHumanDof; ++d) {
      const auto [lo, hi] = params_.ranges[static_cast<std::size_t>(d)];
      const bool pinned = (best.q(d) <= lo && g(d) > 0.0) || (best.q(d) >= hi && g(d) < 0.0);
      A(d, d) += damping * H(d, d) + kRidge * total_weight * inv_var;
      if (pinned) {
        A.row(d).setZero();
        A.col(d).setZero();
        A(d, d) = 1.0;
        rhs(d) = 0.0;
      }
    }
    const Vector12d step = A.ldlt().solve(rhs);
    for (int d = 0; d < kHumanDof; ++d) {
      const auto [lo, hi] = params_.ranges[static_cast<std::size_t>(d)];
      q_try(d) = std::clamp(best.q(d) + step(d), lo, hi);
    }
    const Vector12d moved = q_try - best.q;
    const double predicted_motion2 = moved.dot(H_data * moved);
    const double data_cost = Cost(q_try, scale);
    const double cost = objective(q_try, data_cost);
    if (cost < best.cost) {
      best.q = q_try;
      best.cost = cost;
      best.data_cost = data_cost;
      damping = std::max(damping / 3.0, kMinDamping);
      fresh = true;
      if (predicted_motion2 < tolerance2) break;
    } else {
      if (predicted_motion2 < tolerance2) break;
      damping *= 5.0;
      if (damping > kMaxDamping) break;
    }
  }
  return best;
}

void KeypointFitter::UnbendBackwards(double scale, double reference, Prior* prior, Minimum* m) {
  const int elbow = Dof(HumanDof::kElbowZ);
  const int roll = Dof(HumanDof::kShoulderY);
  const double straight = params_.ranges[static_cast<std::size_t>(elbow)].first;
  if (m->q(elbow) > straight + 1e-9) return;
  HumanPosture flipped = m->q;
  flipped(roll) += M_PI;
  flipped(elbow) = straight + 0.05;
  // Which side the bend is on is the keypoints' to say: the motion model's roll is set aside.
  Prior free_roll;
  if (prior != nullptr) {
    free_roll = *prior;
    free_roll.information.row(roll).setZero();
    free_roll.information.col(roll).setZero();
  }
  Minimum other = Minimise(flipped, scale, prior != nullptr ? &free_roll : nullptr);
  other.q(roll) = reference + std::remainder(other.q(roll) - reference, 2.0 * M_PI);
  other.iterations += m->iterations;
  if (other.data_cost < m->data_cost) {
    *m = other;
    if (prior != nullptr) {
      // The roll starts afresh in the motion model: its prior is the keypoints' alone.
      predicted_covariance_.row(roll).setZero();
      predicted_covariance_.col(roll).setZero();
      predicted_covariance_.row(kHumanDof + roll).setZero();
      predicted_covariance_.col(kHumanDof + roll).setZero();
      predicted_covariance_(roll, roll) = kUnknownVariance;
      predicted_covariance_(kHumanDof + roll, kHumanDof + roll) = kUnknownVariance;
      predicted_state_(kHumanDof + roll) = 0.0;
      predicted_state_(roll) = other.q(roll);
      *prior = PriorOf(predicted_state_, predicted_covariance_);
    }
  } else {
    m->iterations = other.iterations;
  }
}

KeypointFitter::Prior KeypointFitter::PriorOf(const Vector24d& state, const Matrix24d& covariance) {
  Prior prior;
  prior.mean = state.head<kHumanDof>();
  const Matrix12d P = covariance.topLeftCorner<kHumanDof, kHumanDof>();
  prior.information = P.llt().solve(Matrix12d::Identity());
  return prior;
}

void KeypointFitter::Predict(double time_s, Prior* prior) {
  const double dt = std::max(0.0, time_s - state_time_);
  // Constant velocity: q += dt v; white-noise acceleration of sd a per DoF adds
  // a^2 [dt^3/3, dt^2/2; dt^2/2, dt] to each DoF's (posture, velocity) covariance.
  const auto P_qq = covariance_.topLeftCorner<kHumanDof, kHumanDof>();
  const auto P_qv = covariance_.topRightCorner<kHumanDof, kHumanDof>();
  const auto P_vq = covariance_.bottomLeftCorner<kHumanDof, kHumanDof>();
  const auto P_vv = covariance_.bottomRightCorner<kHumanDof, kHumanDof>();
  predicted_state_.head<kHumanDof>() = state_.head<kHumanDof>() + dt * state_.tail<kHumanDof>();
  predicted_state_.tail<kHumanDof>() = state_.tail<kHumanDof>();
  predicted_covariance_.topLeftCorner<kHumanDof, kHumanDof>() =
      P_qq + dt * (P_qv + P_vq) + dt * dt * P_vv;
  predicted_covariance_.topRightCorner<kHumanDof, kHumanDof>() = P_qv + dt * P_vv;
  predicted_covariance_.bottomLeftCorner<kHumanDof, kHumanDof>() = P_vq + dt * P_vv;
  predicted_covariance_.bottomRightCorner<kHumanDof, kHumanDof>() = P_vv;
  for (int d = 0; d < kHumanDof; ++d) {
    const double a2 = params_.acceleration_sd[static_cast<std::size_t>(d)] *
                      params_.acceleration_sd[static_cast<std::size_t>(d)];
    predicted_covariance_(d, d) += a2 * dt * dt * dt / 3.0;
    predicted_covariance_(d, kHumanDof + d) += a2 * dt * dt / 2.0;
    predicted_covariance_(kHumanDof + d, d) += a2 * dt * dt / 2.0;
    predicted_covariance_(kHumanDof + d, kHumanDof + d) += a2 * dt;
  }
  *prior = PriorOf(predicted_state_, predicted_covariance_);
}

void KeypointFitter::Restart(const HumanPosture& q, double scale, double time_s) {
  // The posture as well known as this frame's keypoints say (each DoF within a metre or radian
  // where they say nothing), the velocity within what a tenth of a second of acceleration gives.
  Matrix12d information = KeypointInformation(q, scale);
  information.diagonal().array() += 1.0 / kUnknownVariance;
  covariance_.setZero();
  covariance_.topLeftCorner<kHumanDof, kHumanDof>() =
      information.llt().solve(Matrix12d::Identity());
  for (int d = 0; d < kHumanDof; ++d) {
    const double v = kInitialVelocityTime * params_.acceleration_sd[static_cast<std::size_t>(d)];
    covariance_(kHumanDof + d, kHumanDof + d) = v * v;
  }
  state_.head<kHumanDof>() = q;
  state_.tail<kHumanDof>().setZero();
  state_time_ = time_s;
}

void KeypointFitter::Correct(const HumanPosture& q, double scale, const Prior& prior,
                             double time_s) {
  // The fit is the posterior's posture; the rest of the state follows it through the predicted
  // covariance (Gaussian conditioning on the posture).
  const Matrix12d posterior_q =
      (prior.information + KeypointInformation(q, scale)).llt().solve(Matrix12d::Identity());
  const Eigen::Matrix<double, 2 * kHumanDof, kHumanDof> G =
      predicted_covariance_.leftCols<kHumanDof>() * prior.information;
  state_ = predicted_state_ + G * (q - prior.mean);
  state_.head<kHumanDof>() = q;
  const Matrix12d change =
      posterior_q - predicted_covariance_.topLeftCorner<kHumanDof, kHumanDof>();
  covariance_ = predicted_covariance_;
  covariance_.noalias() += G * change * G.transpose();
  covariance_ = 0.5 * (covariance_ + covariance_.transpose()).eval();
  state_time_ = time_s;
}

int KeypointFitter::PlaceOnKeypoints(const HumanPosture& q, double scale,
                                     std::array<HumanPosture, 4>* starts) {
  auto p = p_.leftCols(used_);
  model_.PointPositions(q, scale, points_, p);
  int trunk = 0;
  for (int i = 0; i < used_; ++i) {
    const HumanBody body = points_[static_cast<std::size_t>(i)].body;
    trunk += body == HumanBody::kPelvis || body == HumanBody::kTorso;
  }
  auto counts = [&](int i) {
    const HumanBody body = points_[static_cast<std::size_t>(i)].body;
    return trunk < 2 || body == HumanBody::kPelvis || body == HumanBody::kTorso;
  };
  double w_sum = 0.0;
  Eigen::Vector3d model_mean = Eigen::Vector3d::Zero();
  Eigen::Vector3d observed_mean = Eigen::Vector3d::Zero();
  for (int i = 0; i < used_; ++i) {
    if (!counts(i)) continue;
    w_sum += weights_(i);
    model_mean += weights_(i) * p.col(i);
    observed_mean += weights_(i) * targets_.col(i);
  }
  model_mean /= w_sum;
  observed_mean /= w_sum;
  // q's own heading is in model_mean and the points; the fit turns them about the pelvis.
  const Eigen::Vector3d t0 = q.head<3>();
  double dot = 0.0;
  double cross = 0.0;
  double spread = 0.0;
  for (int i = 0; i < used_; ++i) {
    if (!counts(i)) continue;
    const Eigen::Vector2d m = (p.col(i) - model_mean).head<2>();
    const Eigen::Vector2d y = (targets_.col(i) - observed_mean).head<2>();
    dot += weights_(i) * m.dot(y);
    cross += weights_(i) * (m.x() * y.y() - m.y() * y.x());
    spread += weights_(i) * std::min(m.squaredNorm(), y.squaredNorm());
  }
  std::array<double, 4> turns = {std::atan2(cross, dot), 0.0, 0.0, 0.0};
  int count = 1;
  if (spread < kMinHeadingSpread * kMinHeadingSpread * w_sum) {
    turns = {0.0, 0.5 * M_PI, M_PI, -0.5 * M_PI};
    count = 4;
  }
  for (int h = 0; h < count; ++h) {
    const double turn = turns[static_cast<std::size_t>(h)];
    const Eigen::Matrix3d R = Eigen::AngleAxisd(turn, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    HumanPosture& start = (*starts)[static_cast<std::size_t>(h)];
    start = q;
    start(Dof(HumanDof::kPelvisRotZ)) += turn;
    start.head<3>() = observed_mean - R * (model_mean - t0);
  }
  return count;
}

bool KeypointFitter::AimArm(double scale, HumanPosture* q) {
  if (elbow_ < 0) return false;
  // Another forearm keypoint gives the forearm's direction (every forearm landmark lies on it).
  Eigen::Vector3d distal = Eigen::Vector3d::Zero();
  double w_distal = 0.0;
  for (int i = 0; i < used_; ++i) {
    if (i == elbow_ || points_[static_cast<std::size_t>(i)].body != HumanBody::kForearm) continue;
    distal += weights_(i) * targets_.col(i);
    w_distal += weights_(i);
  }
  if (w_distal <= 0.0) return false;
  distal /= w_distal;
  const HumanModelParams& mp = model_.params();
  // The torso's frame and the shoulder centre from the model's kinematics at the trunk fit.
  const std::vector<BodyPoint> torso = {{HumanBody::kTorso, mp.p_PS},
                                        {HumanBody::kTorso, mp.p_PS + Eigen::Vector3d::UnitX()},
                                        {HumanBody::kTorso, mp.p_PS + Eigen::Vector3d::UnitY()}};
  Eigen::Matrix3Xd frame(3, 3);
  model_.PointPositions(*q, scale, torso, frame);
  const Eigen::Vector3d shoulder = frame.col(0);
  Eigen::Matrix3d R_WT;
  R_WT.col(0) = (frame.col(1) - shoulder).normalized();
  R_WT.col(1) = (frame.col(2) - shoulder).normalized();
  R_WT.col(2) = R_WT.col(0).cross(R_WT.col(1));
  const Eigen::Vector3d elbow = targets_.col(elbow_);
  const Eigen::Vector3d arm_W = elbow - shoulder;
  const Eigen::Vector3d forearm_W = distal - elbow;
  if (arm_W.norm() < 1e-3 || forearm_W.norm() < 1e-3) return false;
  const Eigen::Vector3d u_T = R_WT.transpose() * arm_W.normalized();
  const Eigen::Vector3d f_T = R_WT.transpose() * forearm_W.normalized();
  // The elbow bends the forearm about the upper arm's z axis: that axis is along u x f, and the
  // bend is the angle between them (the model's forearm nearly continues its upper arm).
  const Eigen::Vector3d u_arm = (mp.p_PE - mp.p_PS).normalized();
  Eigen::Vector3d axis_T = u_T.cross(f_T);
  const double bend = std::atan2(axis_T.norm(), u_T.dot(f_T));
  if (axis_T.norm() < 1e-6) {
    // A straight arm: any axis across it; the fit settles the roll.
    axis_T =
        u_T.cross(std::abs(u_T.z()) < 0.9 ? Eigen::Vector3d::UnitZ() : Eigen::Vector3d::UnitX());
  }
  axis_T.normalize();
  // R_sh takes the upper arm's frame (u_arm, z) at the zero pose to (u_T, axis_T).
  auto frame_of = [](const Eigen::Vector3d& a, const Eigen::Vector3d& c) {
    Eigen::Matrix3d F;
    F.col(0) = a;
    F.col(2) = (c - c.dot(a) * a).normalized();
    F.col(1) = F.col(2).cross(F.col(0));
    return F;
  };
  const Eigen::Matrix3d R_sh =
      frame_of(u_T, axis_T) * frame_of(u_arm, Eigen::Vector3d::UnitZ()).transpose();
  // R_sh = RotX(a) RotZ(b) RotY(g) with rShoulderX = a, rShoulderZ = b, rShoulderY = -g.
  const double b = std::asin(std::clamp(-R_sh(0, 1), -1.0, 1.0));
  const double a = std::atan2(R_sh(2, 1), R_sh(1, 1));
  const double g = std::atan2(R_sh(0, 2), R_sh(0, 0));
  (*q)(Dof(HumanDof::kShoulderX)) = a;
  (*q)(Dof(HumanDof::kShoulderZ)) = b;
  (*q)(Dof(HumanDof::kShoulderY)) = -g;
  (*q)(Dof(HumanDof::kArmTrans)) = arm_W.norm() / scale - (mp.p_PE - mp.p_PS).norm();
  (*q)(Dof(HumanDof::kElbowZ)) = bend;
  return true;
}

KeypointFitter::Minimum KeypointFitter::ColdStart(double scale) {
  Minimum best;
  best.cost = kInf;
  best.data_cost = kInf;
  int iterations = 0;
  auto consider = [&](Minimum m) {
    UnbendBackwards(scale, m.q(Dof(HumanDof::kShoulderY)), nullptr, &m);
    iterations += m.iterations;
    if (m.data_cost < best.data_cost) best = m;
  };
  std::array<HumanPosture, 4> starts;
  // 1. The trunk alone (arm keypoints weighed 0), from the rest posture on the keypoints.
  saved_weights_.head(used_) = weights_.head(used_);
  bool arm_seen = false;
  bool trunk_seen = false;
  for (int i = 0; i < used_; ++i) {
    const HumanBody body = points_[static_cast<std::size_t>(i)].body;
    if (body == HumanBody::kUpperArm || body == HumanBody::kForearm) {
      arm_seen = true;
    } else {
      trunk_seen = true;
    }
  }
  if (arm_seen && trunk_seen) {
    for (int i = 0; i < used_; ++i) {
      const HumanBody body = points_[static_cast<std::size_t>(i)].body;
      if (body == HumanBody::kUpperArm || body == HumanBody::kForearm) weights_(i) = 0.0;
    }
  }
  const int headings = PlaceOnKeypoints(RestPosture(), scale, &starts);
  Minimum trunk;
  trunk.cost = kInf;
  trunk.data_cost = kInf;
  for (int h = 0; h < headings; ++h) {
    const Minimum m = Minimise(starts[static_cast<std::size_t>(h)], scale, nullptr);
    iterations += m.iterations;
    if (m.data_cost < trunk.data_cost) trunk = m;
  }
  weights_.head(used_) = saved_weights_.head(used_);
  // 2. The arm aimed at the observed elbow and forearm, then everything together.
  HumanPosture aimed = trunk.q;
  if (AimArm(scale, &aimed)) consider(Minimise(aimed, scale, nullptr));
  // 3. Generic arm postures when the arm could not be aimed or the aim fits badly.
  const double total_weight = weights_.head(used_).sum();
  if (!(best.data_cost <
        0.25 * params_.max_residual_rms * params_.max_residual_rms * total_weight)) {
    for (const std::array<double, 5>& arm : ArmStarts()) {
      HumanPosture q0 = trunk.q;
      for (int k = 0; k < 5; ++k) {
        q0(Dof(HumanDof::kShoulderX) + k) = arm[static_cast<std::size_t>(k)];
      }
      consider(Minimise(q0, scale, nullptr));
    }
  }
  best.iterations = iterations;
  return best;
}

KeypointFitResult KeypointFitter::Fit(double time_s, const KeypointFrame& frame) {
  if (!std::isfinite(time_s)) Invalid("keypoint frame time must be finite");
  KeypointFitResult result;
  result.keypoints = Gather(frame);
  if (has_fit_ && frame.p == last_frame_.p && frame.confidence == last_frame_.confidence) {
    result = last_result_;
    result.iterations = 0;
    result.cold_start = false;
    result.repeat = true;
    return result;
  }
  if (used_ < params_.min_keypoints) {
    result.status = KeypointFitStatus::kTooFewKeypoints;
    result.body_scale = scale_;
    return result;
  }
  // Size: pooled over the fitted frames of the window so far; the first frame alone, its noise
  // not yet known.
  double scale = scale_;
  const std::optional<ScaleSums> frame_scale = scale_settled_ ? std::nullopt : FrameScale();
  if (frame_scale && scale_denominator_ <= 0.0) {
    scale = std::sqrt(std::clamp(frame_scale->observed / frame_scale->model,
                                 params_.min_body_scale * params_.min_body_scale,
                                 params_.max_body_scale * params_.max_body_scale));
  }
  const double total_weight = weights_.head(used_).sum();
  auto rms = [total_weight](double cost) { return std::sqrt(std::max(0.0, cost) / total_weight); };
  // The motion model's prior, unless it is off or the person was out of sight too long.
  const bool filtered = params_.smooth && has_fit_ && time_s - state_time_ <= params_.max_gap;
  Prior prior;
  if (filtered) Predict(time_s, &prior);
  Minimum fit;
  if (has_fit_) {
    fit = Minimise(filtered ? prior.mean : last_q_, scale, filtered ? &prior : nullptr);
    UnbendBackwards(scale, last_q_(Dof(HumanDof::kShoulderY)), filtered ? &prior : nullptr, &fit);
  }
  if (!has_fit_ || rms(fit.data_cost) > params_.max_residual_rms) {
    Minimum cold = ColdStart(scale);
    cold.iterations += fit.iterations;
    if (!has_fit_ || cold.data_cost < fit.data_cost) {
      fit = cold;
      result.cold_start = true;
      // Unbounded angles start within one turn of zero; later fits follow them continuously.
      for (int d = 0; d < kHumanDof; ++d) {
        const auto [lo, hi] = params_.ranges[static_cast<std::size_t>(d)];
        if (IsAngleDof(d) && std::isinf(lo) && std::isinf(hi)) {
          fit.q(d) = std::remainder(fit.q(d), 2.0 * M_PI);
        }
      }
    } else {
      fit.iterations = cold.iterations;
    }
  }
  result.q = fit.q;
  result.iterations = fit.iterations;
  result.residual_rms = rms(fit.data_cost);
  result.body_scale = scale;
  if (result.residual_rms > params_.max_residual_rms) {
    result.status = KeypointFitStatus::kNoPostureFits;
    return result;
  }
  result.status = KeypointFitStatus::kFitted;
  if (params_.smooth) {
    if (filtered && !result.cold_start) {
      Correct(fit.q, scale, prior, time_s);
    } else {
      Restart(fit.q, scale, time_s);
    }
  }
  last_q_ = fit.q;
  has_fit_ = true;
  last_result_ = result;
  last_frame_.p = frame.p;  // same shape every frame: no allocation after the first
  last_frame_.confidence = frame.confidence;
  if (!scale_settled_) {
    if (!first_time_) first_time_ = time_s;
    if (frame_scale) {
      // The fit's residual estimates the noise variance per coordinate at weight 1 (3 used
      // coordinates less the 12 DoF); with it the frame's pairs join the pool.
      const int dof = 3 * used_ - kHumanDof;
      const double variance = dof > 0 ? fit.data_cost / dof : 0.0;
      scale_numerator_ += frame_scale->observed - variance * frame_scale->noise;
      scale_denominator_ += frame_scale->model;
      scale = PooledScale();
    }
    scale_ = scale;
    if (time_s - *first_time_ >= params_.body_scale_window && scale_denominator_ > 0.0) {
      scale_settled_ = true;
    }
  }
  return result;
}

}  // namespace foresight::motion
