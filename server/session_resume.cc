#include "server/session_resume.h"

#include <cstdio>

#include "server/errors.h"
#include "server/session_settings.h"

namespace foresight::server {
namespace {

uint64_t Fnv1a(const std::string& bytes, uint64_t h = 14695981039346656037ull) {
  for (const char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ull;
  }
  return h;
}

std::string Hex(uint64_t h) {
  char hex[17];
  std::snprintf(hex, sizeof(hex), "%016llx", static_cast<unsigned long long>(h));
  return hex;
}

}  // namespace

std::string ResumeKey(const std::string& model_digest, const std::string& scene_identity) {
  // The separator keeps ("ab", "c") and ("a", "bc") apart.
  return Hex(Fnv1a(scene_identity, Fnv1a(std::string(1, '\0'), Fnv1a(model_digest))));
}

std::string SceneIdentity(const std::string& scene_id, const std::string& scene_json) {
  return scene_id.empty() ? "json:" + Hex(Fnv1a(scene_json)) : "id:" + scene_id;
}

grpc::Status CheckResume(const v1::SessionResume& resume, const std::string& key, int max_poses,
                         const motion::JointSet& joints) {
  if (resume.poses_size() > max_poses) {
    return ErrorWithReason(grpc::StatusCode::RESOURCE_EXHAUSTED,
                           "start.resume.poses: " + std::to_string(resume.poses_size()) +
                               " poses, more than this server's --max-resume-poses " +
                               std::to_string(max_poses),
                           "RESUME_HISTORY_TOO_LONG");
  }
  if (resume.resume_key() != key) {
    return InvalidField("start.resume.resume_key",
                        resume.resume_key().empty()
                            ? "required: the SessionStarted.resume_key of the session to continue"
                            : Quoted(resume.resume_key()) +
                                  " is the key of another model or scene than this start's "
                                  "(its key is '" +
                                  key + "'): a history only continues the session it came from");
  }
  for (int i = 0; i < resume.poses_size(); ++i) {
    const std::string field = "start.resume.poses[" + std::to_string(i) + "]";
    motion::KeypointFrame frame;
    grpc::Status valid = resume.poses(i).keypoints_size() > 0
                             ? ToKeypointFrame(resume.poses(i), joints, field, &frame)
                             : CheckPose(resume.poses(i), field);
    if (!valid.ok()) return valid;
    if (i > 0 && resume.poses(i).time() < resume.poses(i - 1).time()) {
      return InvalidField(field + ".time", "before the previous pose's time");
    }
  }
  return grpc::Status::OK;
}

grpc::Status ResumableEnd(const std::string& reason, const std::string& message,
                          const std::string& session_id, const std::string& key, uint64_t ticks) {
  return ErrorWithReason(
      grpc::StatusCode::UNAVAILABLE, message, reason,
      {{"session_id", session_id}, {"resume_key", key}, {"ticks", std::to_string(ticks)}});
}

}  // namespace foresight::server
