#include "core/motion/trajectory.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace foresight::motion {
namespace {

constexpr double kTwoPi = 2.0 * M_PI;

}  // namespace

const std::array<std::string_view, kHumanDof>& HumanDofNames() {
  static const std::array<std::string_view, kHumanDof> kNames = {
      "PelvisTransX", "PelvisTransY", "PelvisTransZ", "PelvisRotZ", "TorsoX",    "TorsoY",
      "TorsoZ",       "rShoulderX",   "rShoulderZ",   "rShoulderY", "rArmTrans", "rElbowZ"};
  return kNames;
}

std::string JoinDofNames(const std::vector<int>& dofs) {
  std::string names;
  for (size_t i = 0; i < dofs.size(); ++i) {
    if (i > 0) names += ", ";
    const int d = dofs[i];
    names += d >= 0 && d < kHumanDof ? std::string(HumanDofNames()[static_cast<size_t>(d)])
                                     : "DoF " + std::to_string(d);
  }
  return names;
}

bool IsAngleDof(int dof) {
  return dof >= static_cast<int>(HumanDof::kPelvisRotZ) &&
         dof != static_cast<int>(HumanDof::kArmTrans) && dof < kHumanDof;
}

Trajectory ResampleUniform(const Trajectory& in, int samples) {
  if (in.size() < 2 || samples < 2) {
    throw std::invalid_argument("ResampleUniform: need at least 2 postures in and out (" +
                                in.source + " has " + std::to_string(in.size()) + ", asked " +
                                std::to_string(samples) + ")");
  }
  Trajectory out;
  out.timed = in.timed;
  out.source = in.source;
  out.time.resize(samples);
  out.q.resize(in.q.rows(), samples);
  const double t0 = in.time(0);
  const double t1 = in.time(in.size() - 1);
  int j = 0;  // in.time(j) <= t < in.time(j + 1)
  for (int i = 0; i < samples; ++i) {
    const double t = t0 + (t1 - t0) * i / (samples - 1);
    while (j + 2 < in.size() && in.time(j + 1) <= t) ++j;
    const double span = in.time(j + 1) - in.time(j);
    const double a = span > 0.0 ? std::clamp((t - in.time(j)) / span, 0.0, 1.0) : 0.0;
    out.time(i) = t;
    out.q.col(i) = (1.0 - a) * in.q.col(j) + a * in.q.col(j + 1);
  }
  return out;
}

const Eigen::VectorXd& AngleUnwrapper::Unwrap(const Eigen::Ref<const Eigen::VectorXd>& q) {
  unwrapped_ = q;
  if (!has_accepted_ || accepted_.size() != q.size()) {
    offset_.setZero(q.size());
    return unwrapped_;
  }
  offset_ = accepted_offset_;
  for (Eigen::Index d = 0; d < q.size(); ++d) {
    if (!IsAngleDof(static_cast<int>(d))) continue;
    const double previous_raw = accepted_[d] - offset_[d];
    const double jump = q[d] - previous_raw;
    if (std::abs(jump) > M_PI) offset_[d] -= kTwoPi * std::round(jump / kTwoPi);
    unwrapped_[d] = q[d] + offset_[d];
  }
  return unwrapped_;
}

void AngleUnwrapper::Accept() {
  accepted_ = unwrapped_;
  accepted_offset_ = offset_;
  has_accepted_ = true;
}

void AngleUnwrapper::Reset() { has_accepted_ = false; }

void UnwrapAngles(Eigen::MatrixXd* q) {
  AngleUnwrapper unwrapper;
  for (Eigen::Index i = 0; i < q->cols(); ++i) {
    q->col(i) = unwrapper.Unwrap(q->col(i));
    unwrapper.Accept();
  }
}

}  // namespace foresight::motion
