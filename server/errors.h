#pragma once

#include <grpcpp/support/status.h>

#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace foresight::server {

// Bounds on what an error status carries back: the status message and its details travel in
// the call's trailers, which a client refuses past its metadata limit (8 KiB by default in gRPC),
// so a status that echoes a client's long string would turn into RESOURCE_EXHAUSTED.
inline constexpr size_t kMaxEchoBytes = 64;          // a client string quoted in a message
inline constexpr size_t kMaxMessageBytes = 1024;     // one status message or violation description
inline constexpr size_t kMaxViolationsBytes = 2048;  // every violation of one status together

// `value` quoted for a message, cut to kMaxEchoBytes with a note of its length when longer:
// 'abc', or 'abcd...' (10000 bytes).
[[nodiscard]] std::string Quoted(std::string_view value);

// `message` cut to `max_bytes` (a cut is marked "..."), for messages that embed exception texts.
[[nodiscard]] std::string Bounded(std::string message, size_t max_bytes = kMaxMessageBytes);

// The field violations of one malformed request, gathered while validating it and returned as
// INVALID_ARGUMENT with a google.rpc.BadRequest detail (AIP-193): every gRPC client library can
// decode it from the grpc-status-details-bin trailer. Field paths are dotted proto paths with
// indices, e.g. "trajectory.positions[13]".
class FieldViolations {
 public:
  // A description that begins with "<field>: " loses that prefix (the message adds it).
  void Add(std::string field, std::string description);
  [[nodiscard]] bool empty() const { return violations_.empty(); }
  [[nodiscard]] size_t size() const { return violations_.size(); }

  // INVALID_ARGUMENT whose message lists the violations ("field: description; ..."), with the
  // BadRequest detail. Within kMaxViolationsBytes: descriptions are cut to kMaxMessageBytes and
  // violations past the budget are counted ("; and 12 more") instead of listed. Requires
  // !empty().
  [[nodiscard]] grpc::Status ToStatus() const;

 private:
  struct Violation {
    std::string field;
    std::string description;
  };
  std::vector<Violation> violations_;
};

// INVALID_ARGUMENT for one offending field, with the BadRequest detail.
[[nodiscard]] grpc::Status InvalidField(std::string field, std::string description);

// FAILED_PRECONDITION with `message`: a request that is valid but out of order or too early.
[[nodiscard]] grpc::Status FailedPrecondition(const std::string& message);

// A status of `code` with a google.rpc.ErrorInfo detail (domain "foresight.v1", `reason` in
// UPPER_SNAKE_CASE), for errors a client may want to branch on.
[[nodiscard]] grpc::Status ErrorWithReason(grpc::StatusCode code, const std::string& message,
                                           const std::string& reason);
// The same with ErrorInfo.metadata (what the client needs to act on the reason).
[[nodiscard]] grpc::Status ErrorWithReason(grpc::StatusCode code, const std::string& message,
                                           const std::string& reason,
                                           const std::map<std::string, std::string>& metadata);

}  // namespace foresight::server
