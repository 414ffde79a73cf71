#pragma once

#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <exception>
#include <memory>
#include <string>
#include <utility>

#include "server/bidi_stream.h"
#include "server/errors.h"
#include "server/log.h"

namespace foresight::server {

// One unary call of a method registered with WithRawCallbackMethod_*: the request parsed from the
// raw bytes, the response to fill in, and Finish. Reading raw bytes lets a body that is not a
// `Request` get INVALID_ARGUMENT with details (gRPC 1.51's typed handler answers it with a bare
// UNIMPLEMENTED). Shared by the handler and whatever finishes the call later (a pool task);
// Finish counts once.
template <class Request, class Response>
class UnaryCall {
 public:
  UnaryCall(grpc::CallbackServerContext* context, grpc::ByteBuffer* response_bytes)
      : context_(context), reactor_(context->DefaultReactor()), response_bytes_(response_bytes) {}

  grpc::CallbackServerContext* context() const { return context_; }
  // The call's reactor (gRPC's default one: the context makes it once).
  grpc::ServerUnaryReactor* reactor() const { return reactor_; }
  Request request;
  Response response;

  // Serializes `response` when `status` is OK and ends the call; later calls do nothing.
  void Finish(const grpc::Status& status) {
    if (finished_.exchange(true)) return;
    if (status.ok()) SerializeMessage(response, response_bytes_);
    reactor_->Finish(status);
  }
  [[nodiscard]] bool finished() const { return finished_.load(); }

 private:
  grpc::CallbackServerContext* const context_;
  grpc::ServerUnaryReactor* const reactor_;
  grpc::ByteBuffer* const response_bytes_;
  std::atomic<bool> finished_{false};
};

// Serves one raw unary call: parses the body (INVALID_ARGUMENT when it is not a Request), then
// runs handler(std::shared_ptr<UnaryCall<Request, Response>>), which finishes the call now or
// hands it to a task that does. An exception escaping the handler (a gRPC callback thread must
// never throw: the process would end) finishes the call with INTERNAL, unless it was finished.
// Returns the reactor for gRPC.
template <class Request, class Response, class Handler>
grpc::ServerUnaryReactor* ServeUnary(grpc::CallbackServerContext* context,
                                     const grpc::ByteBuffer* request_bytes,
                                     grpc::ByteBuffer* response_bytes, const Handler& handler) {
  auto call = std::make_shared<UnaryCall<Request, Response>>(context, response_bytes);
  grpc::ServerUnaryReactor* const reactor = call->reactor();
  grpc::ByteBuffer body(*request_bytes);  // shares the slices; Deserialize consumes its argument
  if (!ParseMessage(&body, &call->request)) {
    call->Finish(Unparseable(Request::descriptor()->full_name(), 1));
    return reactor;
  }
  try {
    handler(call);
  } catch (const std::exception& e) {
    spdlog::error("event=handler_failed method={} error={}", Request::descriptor()->name(),
                  LogValue(e.what()));
    call->Finish(grpc::Status(grpc::StatusCode::INTERNAL,
                              Bounded(std::string("internal error: ") + e.what())));
  } catch (...) {
    call->Finish(grpc::Status(grpc::StatusCode::INTERNAL, "internal error"));
  }
  return reactor;
}

}  // namespace foresight::server
