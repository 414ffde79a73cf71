#include "server/keypoint_pose.h"

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "core/session/session.h"

namespace foresight::server {
namespace {

std::string Str(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

}  // namespace

void ParseKeypointOptions(const v1::KeypointOptions& options, KeypointSettings* out,
                          FieldViolations* v) {
  const std::string field = "start.keypoints";
  if (!options.joint_map_json().empty()) {
    if (!options.joint_set().empty()) {
      v->Add(field + ".joint_set", "give joint_set or joint_map_json, not both");
    } else if (options.joint_map_json().size() > kMaxJointMapJsonBytes) {
      v->Add(field + ".joint_map_json", "at most " + std::to_string(kMaxJointMapJsonBytes) +
                                            " bytes, got " +
                                            std::to_string(options.joint_map_json().size()));
    } else {
      try {
        out->joints = motion::ParseJointMap(options.joint_map_json(), "joint map");
      } catch (const std::invalid_argument& e) {
        v->Add(field + ".joint_map_json", e.what());
      }
    }
  } else if (!options.joint_set().empty()) {
    const motion::JointSet* set = motion::BuiltinJointSet(options.joint_set());
    if (set == nullptr) {
      std::string known;
      for (const std::string& n : motion::BuiltinJointSetNames()) {
        known += (known.empty() ? "" : ", ") + n;
      }
      v->Add(field + ".joint_set", "unknown joint set '" + options.joint_set().substr(0, 64) +
                                       "' (built in: " + known +
                                       "; or send a joint map in joint_map_json)");
    } else {
      out->joints = *set;
    }
  }
  const double scale = options.body_scale();
  if (scale != 0.0) {
    const motion::KeypointFitParams limits;
    if (!(scale >= limits.min_body_scale && scale <= limits.max_body_scale)) {
      v->Add(field + ".body_scale", "must be 0 (estimated) or in [" + Str(limits.min_body_scale) +
                                        ", " + Str(limits.max_body_scale) + "], got " + Str(scale));
    } else {
      out->body_scale = scale;
    }
  }
}

grpc::Status ToKeypointFrame(const v1::HumanPose& pose, const motion::JointSet& set,
                             const std::string& field, motion::KeypointFrame* out) {
  FieldViolations v;
  // Bounded as an angle pose's time: a far time would stretch the fit's motion model first.
  if (!(std::abs(pose.time()) <= session::kMaxSessionTime)) {
    v.Add(field + ".time", "must be finite and within +-" + Str(session::kMaxSessionTime) +
                               " s, got " + Str(pose.time()));
  }
  if (pose.positions_size() != 0) {
    v.Add(field + ".positions", "give the 12 DoF or keypoints, not both");
  }
  if (pose.keypoints_size() > static_cast<int>(set.joints.size())) {
    v.Add(field + ".keypoints", "at most one per joint of joint set " + set.name + " (" +
                                    std::to_string(set.joints.size()) + "), got " +
                                    std::to_string(pose.keypoints_size()));
    return v.ToStatus();
  }
  std::vector<motion::NamedKeypoint> keypoints(static_cast<std::size_t>(pose.keypoints_size()));
  for (int i = 0; i < pose.keypoints_size(); ++i) {
    const v1::Keypoint& k = pose.keypoints(i);
    motion::NamedKeypoint& n = keypoints[static_cast<std::size_t>(i)];
    n.name = k.name();
    n.p = Eigen::Vector3d(k.position().x(), k.position().y(), k.position().z());
    n.confidence = k.confidence();
  }
  if (const std::optional<motion::KeypointProblem> problem =
          motion::CheckKeypoints(set, keypoints)) {
    v.Add(field + ".keypoints[" + std::to_string(problem->index) + "]." + problem->field,
          problem->message);
  }
  if (!v.empty()) return v.ToStatus();
  *out = motion::ToKeypointFrame(set, keypoints);
  return grpc::Status::OK;
}

PersonFit::PersonFit(const motion::HumanModel& model, const KeypointSettings& settings)
    : fitter_(model, settings.joints, {}, settings.body_scale) {}

std::optional<motion::HumanPosture> PersonFit::Fit(double time_s,
                                                   const motion::KeypointFrame& frame,
                                                   std::string* problem) {
  const motion::KeypointFitResult r = fitter_.Fit(time_s, frame);
  if (r.status == motion::KeypointFitStatus::kFitted) {
    ++fitted_;
    residual_rms_ = r.residual_rms;
    body_scale_ = r.body_scale;
    return r.q;
  }
  ++ignored_;
  const motion::KeypointFitParams& p = fitter_.params();
  if (r.status == motion::KeypointFitStatus::kTooFewKeypoints) {
    *problem = std::to_string(r.keypoints) + " keypoints with a confidence above 0 stand for " +
               "points of the human model; the fit needs " + std::to_string(p.min_keypoints);
  } else {
    *problem = "no posture of the human model fits the keypoints: the best leaves " +
               Str(r.residual_rms) + " m RMS, above " + Str(p.max_residual_rms) + " m";
  }
  return std::nullopt;
}

void PersonFit::Fill(v1::KeypointFitReport* out) const {
  out->set_residual_rms(residual_rms_);
  out->set_body_scale(fitted_ > 0 ? body_scale_ : fitter_.body_scale());
  out->set_body_scale_settled(fitter_.body_scale_settled());
  out->set_poses_fitted(fitted_);
  out->set_poses_ignored(ignored_);
}

}  // namespace foresight::server
