#pragma once

#include <grpcpp/grpcpp.h>

#include <cstdint>
#include <optional>
#include <string>

#include "core/motion/human_model.h"
#include "core/motion/joint_set.h"
#include "core/motion/keypoint_fit.h"
#include "foresight/v1/planning_service.pb.h"
#include "server/errors.h"

namespace foresight::server {

// Largest SessionStart.keypoints.joint_map_json accepted, bytes.
inline constexpr std::size_t kMaxJointMapJsonBytes = 1 << 20;

// How a session reads keypoint poses (SessionStart.keypoints, defaults filled in).
struct KeypointSettings {
  motion::JointSet joints = motion::AzureKinectJointSet();
  std::optional<double> body_scale;  // given size, [0.7, 1.4]; unset = estimated
};

// Validates `options` into *out, adding a violation per offending field to *v
// ("start.keypoints.joint_set", ".joint_map_json" with the parser's message, ".body_scale").
void ParseKeypointOptions(const v1::KeypointOptions& options, KeypointSettings* out,
                          FieldViolations* v);

// The frame of a keypoint pose (pose.keypoints not empty) in `set`'s order. INVALID_ARGUMENT
// naming `field`.time for a time that is not finite or beyond +-session::kMaxSessionTime,
// `field`.positions when positions are given too, and `field`.keypoints[i].name / .position /
// .confidence for an unknown joint, a joint given twice, a non-finite or far coordinate, or a
// confidence outside [0, 1].
[[nodiscard]] grpc::Status ToKeypointFrame(const v1::HumanPose& pose, const motion::JointSet& set,
                                           const std::string& field, motion::KeypointFrame* out);

// One person's keypoint fit on a session (the drain task's): the fitter, warm-started pose to
// pose, and what TickUpdate.keypoint_fit reports.
class PersonFit {
 public:
  // Throws std::invalid_argument as motion::KeypointFitter does (settings ParseKeypointOptions
  // accepted are valid).
  PersonFit(const motion::HumanModel& model, const KeypointSettings& settings);

  // Fits the frame at time_s. The posture, or nullopt with *problem saying why no posture fits
  // (the pose is then ignored, the fit's state unchanged, and counted).
  std::optional<motion::HumanPosture> Fit(double time_s, const motion::KeypointFrame& frame,
                                          std::string* problem);

  // Whether a keypoint pose came yet (fitted or not).
  [[nodiscard]] bool any() const { return fitted_ + ignored_ > 0; }
  void Fill(v1::KeypointFitReport* out) const;

 private:
  motion::KeypointFitter fitter_;
  double residual_rms_ = 0.0;
  double body_scale_ = 1.0;
  uint64_t fitted_ = 0;
  uint64_t ignored_ = 0;
};

}  // namespace foresight::server
