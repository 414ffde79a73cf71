#pragma once

#include <grpcpp/support/status.h>

#include <cstdint>
#include <string>

#include "core/motion/joint_set.h"
#include "foresight/v1/planning_service.pb.h"

namespace foresight::server {

// google.rpc.ErrorInfo reasons of a session that a server ended so that its client continues it
// in a new session (SessionStart.resume), through a balancer on another replica. Both come with
// UNAVAILABLE and the metadata session_id, resume_key and ticks.
inline constexpr char kSessionDraining[] = "SESSION_DRAINING";  // the server is shutting down
inline constexpr char kSessionExpired[] = "SESSION_EXPIRED";    // --max-session-age reached

// Default of --max-resume-poses: the most poses a SessionResume may carry (20000: 11 minutes at
// 30 Hz, about 2.5 MB; the same bound as a session's queue of waiting messages).
inline constexpr int kDefaultMaxResumePoses = 20000;

// The key of a session's model and scene (SessionStarted.resume_key): 16 hex digits of FNV-1a-64
// over the model's content digest and the scene's identity.
[[nodiscard]] std::string ResumeKey(const std::string& model_digest,
                                    const std::string& scene_identity);

// The identity of a session's scene: "id:<scene_id>" for a scene of the server's directory,
// "json:" and the FNV-1a-64 of the text for an inline scene.
[[nodiscard]] std::string SceneIdentity(const std::string& scene_id, const std::string& scene_json);

// Checks `resume` (SessionStart.resume) for a session whose own key is `key`, before any of it is
// used: RESOURCE_EXHAUSTED (ErrorInfo RESUME_HISTORY_TOO_LONG) for more than `max_poses` poses;
// INVALID_ARGUMENT naming start.resume.resume_key for a key of another model or scene, and
// start.resume.poses[i]... for a malformed pose (as a streamed pose is checked) or one earlier
// than the pose before it; keypoint poses are checked against `joints`.
[[nodiscard]] grpc::Status CheckResume(
    const v1::SessionResume& resume, const std::string& key, int max_poses,
    const motion::JointSet& joints = motion::AzureKinectJointSet());

// The status a session ends with when its server ends it resumably: UNAVAILABLE with
// ErrorInfo{reason, metadata {session_id, resume_key, ticks}}.
[[nodiscard]] grpc::Status ResumableEnd(const std::string& reason, const std::string& message,
                                        const std::string& session_id, const std::string& key,
                                        uint64_t ticks);

}  // namespace foresight::server
