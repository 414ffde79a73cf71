#include "server/errors.h"

#include <grpcpp/support/error_details.h>

#include <utility>

#include "core/common/demand.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

namespace foresight::server {

std::string Quoted(std::string_view value) {
  if (value.size() <= kMaxEchoBytes) return "'" + std::string(value) + "'";
  return "'" + std::string(value.substr(0, kMaxEchoBytes)) + "...' (" +
         std::to_string(value.size()) + " bytes)";
}

std::string Bounded(std::string message, size_t max_bytes) {
  if (message.size() <= max_bytes) return message;
  message.resize(max_bytes > 3 ? max_bytes - 3 : 0);
  return message + "...";
}

void FieldViolations::Add(std::string field, std::string description) {
  // Core messages often begin with the name of their input, which the server calls by the
  // field's path ("bundle: ...", "start.scene_json: ..."): the message names the field once.
  const std::string prefix = field + ": ";
  if (description.compare(0, prefix.size(), prefix) == 0) description.erase(0, prefix.size());
  violations_.push_back(
      {Bounded(std::move(field), kMaxEchoBytes * 2), Bounded(std::move(description))});
}

grpc::Status FieldViolations::ToStatus() const {
  FORESIGHT_DEMAND(!violations_.empty());
  std::string message;
  google::rpc::BadRequest bad_request;
  size_t listed = 0;
  for (const Violation& v : violations_) {
    const std::string entry = v.field + ": " + v.description;
    // The first violation is always listed (it fits: both parts are bounded).
    if (listed > 0 && message.size() + 2 + entry.size() > kMaxViolationsBytes) break;
    if (!message.empty()) message += "; ";
    message += entry;
    google::rpc::BadRequest::FieldViolation* fv = bad_request.add_field_violations();
    fv->set_field(v.field);
    fv->set_description(v.description);
    ++listed;
  }
  if (listed < violations_.size()) {
    message += "; and " + std::to_string(violations_.size() - listed) + " more";
  }
  google::rpc::Status rich;
  rich.set_code(static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  rich.set_message(message);
  rich.add_details()->PackFrom(bad_request);
  grpc::Status status;
  (void)grpc::SetErrorDetails(rich, &status);
  return status;
}

grpc::Status InvalidField(std::string field, std::string description) {
  FieldViolations v;
  v.Add(std::move(field), std::move(description));
  return v.ToStatus();
}

grpc::Status FailedPrecondition(const std::string& message) {
  return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, message);
}

grpc::Status ErrorWithReason(grpc::StatusCode code, const std::string& message,
                             const std::string& reason) {
  return ErrorWithReason(code, message, reason, {});
}

grpc::Status ErrorWithReason(grpc::StatusCode code, const std::string& message,
                             const std::string& reason,
                             const std::map<std::string, std::string>& metadata) {
  google::rpc::ErrorInfo info;
  info.set_reason(reason);
  info.set_domain("foresight.v1");
  for (const auto& [key, value] : metadata) (*info.mutable_metadata())[key] = value;
  google::rpc::Status rich;
  rich.set_code(static_cast<int>(code));
  rich.set_message(message);
  rich.add_details()->PackFrom(info);
  grpc::Status status;
  (void)grpc::SetErrorDetails(rich, &status);
  return status;
}

}  // namespace foresight::server
