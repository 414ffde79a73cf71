#pragma once

#include <grpcpp/grpcpp.h>
#include <grpcpp/impl/codegen/proto_utils.h>
#include <spdlog/spdlog.h>

#include <cstdint>
#include <deque>
#include <exception>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>

#include "server/errors.h"
#include "server/log.h"

namespace foresight::server {

// Parses one message received as raw bytes; false when the bytes are not a `Message`.
template <class Message>
[[nodiscard]] bool ParseMessage(grpc::ByteBuffer* bytes, Message* message) {
  return grpc::SerializationTraits<Message>::Deserialize(bytes, message).ok();
}

// Serializes `message` into `bytes` for a raw write.
template <class Message>
void SerializeMessage(const Message& message, grpc::ByteBuffer* bytes) {
  bool own = false;
  (void)grpc::SerializationTraits<Message>::Serialize(message, bytes, &own);
}

// The INVALID_ARGUMENT of a message that is not a `type_name` (gRPC's typed API cannot tell it
// from the client's half-close, which is why the services read raw bytes).
[[nodiscard]] inline grpc::Status Unparseable(const std::string& type_name, int64_t index) {
  return ErrorWithReason(grpc::StatusCode::INVALID_ARGUMENT,
                         "message " + std::to_string(index) + " of the call is not a valid " +
                             type_name + " (malformed protobuf)",
                         "MALFORMED_MESSAGE");
}

// A bidirectional-stream reactor that other threads can write to safely. It keeps the callback
// API's rules in one place:
//  - at most one write outstanding (a second StartWrite aborts the process in gRPC 1.51);
//  - latest-wins delivery for state updates: an unsent "latest" message is replaced by a newer
//    one instead of queueing; "reliable" messages (few and important) wait in a short FIFO;
//  - Finish exactly once, only when no write is outstanding, even after a cancel;
//  - no gRPC call while holding the reactor's mutex (reactions may run inline);
//  - the reactor outlives its gRPC call as long as a worker holds a shared_ptr to it, and every
//    Send/Finish after the call is done is a no-op.
// Reads run one at a time: each message reaches OnRequest on a gRPC thread, which must not block;
// the next read starts when it returns, unless the stream is finishing.
// Messages travel as raw bytes (the service registers the method with WithRawCallbackMethod_*)
// and are parsed here, so that a malformed message ends the call with INVALID_ARGUMENT instead of
// passing for the client's half-close. No exception leaves a reaction (it would end the process):
// one escaping OnRequest or OnReadsDone ends the call with INTERNAL.
//
// Create with Start(std::make_shared<Derived>(...)) from the service method and return the raw
// pointer to gRPC.
template <class Request, class Response>
class BidiStream : public grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>,
                   public std::enable_shared_from_this<BidiStream<Request, Response>> {
 public:
  using Reactor = grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>;

  // Keeps `stream` alive until its call is done and starts reading. Returns the reactor for gRPC.
  template <class Derived>
  static Reactor* Start(std::shared_ptr<Derived> stream) {
    BidiStream* base = stream.get();
    base->self_ = std::move(stream);
    base->StartRead(&base->read_buffer_);
    return base;
  }

  // Queues a message that must be delivered, in order, before any later reliable message and
  // before the latest-wins slot. Returns false when the stream is already finishing or done.
  bool SendReliable(Response message) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (finishing_ || done_) return false;
    reliable_.push_back(std::move(message));
    Pump(lock);
    return true;
  }

  // Puts `message` in the latest-wins slot. Returns the number of unsent messages it replaced
  // (0 or 1); -1 when the stream is already finishing or done.
  int SendLatest(Response message) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (finishing_ || done_) return -1;
    const int replaced = latest_.has_value() ? 1 : 0;
    latest_ = std::move(message);
    Pump(lock);
    return replaced;
  }

  // As SendLatest, but `finalize(Response* message, bool replacing)` completes the message under
  // the stream's lock, told whether it replaces an unsent one: a message built against what the
  // client last received (a delta) can then be made exact. `finalize` must not call into gRPC or
  // this stream. Returns as SendLatest (finalize is not called when -1).
  template <class Finalize>
  int SendLatestFinalized(Response message, Finalize&& finalize) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (finishing_ || done_) return -1;
    const int replaced = latest_.has_value() ? 1 : 0;
    finalize(&message, replaced == 1);
    latest_ = std::move(message);
    Pump(lock);
    return replaced;
  }

  // Ends the call with `status` after everything queued (reliable messages, then the latest-wins
  // slot) has been written. Only the first finishing call counts; returns whether this one did.
  bool FinishAfterPending(grpc::Status status) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (finishing_ || done_) return false;
    finishing_ = true;
    final_status_ = std::move(status);
    Pump(lock);
    return true;
  }

  // Ends the call with `status` once the outstanding write (if any) completes. With `flush`,
  // queued reliable messages are sent first and the latest-wins slot is dropped; without, both
  // are dropped. Only the first call counts; returns whether this one did.
  bool FinishWith(grpc::Status status, bool flush = false) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (finishing_ || done_) return false;
    finishing_ = true;
    final_status_ = std::move(status);
    latest_.reset();
    if (!flush) reliable_.clear();
    Pump(lock);
    return true;
  }

  // True once FinishWith was called or the call is done.
  bool finishing() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return finishing_ || done_;
  }

 protected:
  explicit BidiStream(grpc::CallbackServerContext* context) : context_(context) {}

  grpc::CallbackServerContext* context() const { return context_; }

  // One message read from the client (gRPC thread; must not block). The stream reads the next
  // one when this returns, unless FinishWith was called.
  virtual void OnRequest(const Request& request) = 0;
  // The client half-closed the stream (no more messages) while the call is live.
  virtual void OnReadsDone() {}
  // The call was cancelled (client gone, deadline, server shutdown). The stream finishes itself
  // with CANCELLED unless FinishWith was called before.
  virtual void OnCancelled() {}
  // The call is over; no gRPC operation is possible any more. Release what the stream holds.
  virtual void OnFinished() {}

 private:
  void OnReadDone(bool ok) override {
    if (finishing()) return;  // the answer is decided; later messages do not matter
    if (!ok) {
      // Half-close, or the call broke (then OnCancel follows or came first).
      if (!context_->IsCancelled()) Guarded("half-close", [this] { OnReadsDone(); });
      return;
    }
    ++messages_read_;
    request_.Clear();
    if (!ParseMessage(&read_buffer_, &request_)) {
      FinishWith(Unparseable(Request::descriptor()->full_name(), messages_read_));
      return;
    }
    Guarded("message", [this] { OnRequest(request_); });
    if (!finishing()) this->StartRead(&read_buffer_);
  }

  // Runs one reaction of the derived stream; an exception ends the call with INTERNAL.
  template <class Reaction>
  void Guarded(const char* what, const Reaction& reaction) {
    try {
      reaction();
    } catch (const std::exception& e) {
      spdlog::error("event=reaction_failed stream={} stage={} error={}",
                    Request::descriptor()->name(), what, LogValue(e.what()));
      FinishWith(grpc::Status(grpc::StatusCode::INTERNAL,
                              Bounded(std::string("internal error: ") + e.what())));
    } catch (...) {
      spdlog::error("event=reaction_failed stream={} stage={} error=unknown",
                    Request::descriptor()->name(), what);
      FinishWith(grpc::Status(grpc::StatusCode::INTERNAL, "internal error"));
    }
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mutex_);
    write_in_flight_ = false;
    if (!ok && !finishing_) {
      // The client is gone; nothing more can be written.
      finishing_ = true;
      final_status_ = grpc::Status(grpc::StatusCode::CANCELLED, "write failed: client gone");
      reliable_.clear();
      latest_.reset();
    }
    Pump(lock);
  }

  void OnCancel() override {
    Guarded("cancel", [this] { OnCancelled(); });
    FinishWith(grpc::Status(grpc::StatusCode::CANCELLED, "call cancelled"));
  }

  void OnDone() override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
      reliable_.clear();
      latest_.reset();
    }
    try {
      OnFinished();
    } catch (const std::exception& e) {
      spdlog::error("event=reaction_failed stream={} stage=done error={}",
                    Request::descriptor()->name(), LogValue(e.what()));
    }
    // May destroy *this: touch no member afterwards.
    std::shared_ptr<BidiStream> self = std::move(self_);
  }

  // Starts the next write, or the finish, if nothing is in flight. Called with the lock held;
  // releases it before calling into gRPC.
  void Pump(std::unique_lock<std::mutex>& lock) {
    if (write_in_flight_ || finish_started_ || done_) return;
    if (!reliable_.empty()) {
      writing_ = std::move(reliable_.front());
      reliable_.pop_front();
    } else if (latest_.has_value()) {
      writing_ = std::move(*latest_);
      latest_.reset();
    } else if (finishing_) {
      finish_started_ = true;
      grpc::Status status = std::move(final_status_);
      lock.unlock();
      this->Finish(std::move(status));
      return;
    } else {
      return;
    }
    write_in_flight_ = true;
    lock.unlock();
    // Only the writer touches writing_ and write_buffer_ until OnWriteDone.
    write_buffer_.Clear();
    SerializeMessage(writing_, &write_buffer_);
    this->StartWrite(&write_buffer_);
  }

  grpc::CallbackServerContext* const context_;
  mutable std::mutex mutex_;
  grpc::ByteBuffer read_buffer_;  // the outstanding read; gRPC threads only
  Request request_;               // the message read last, parsed
  int64_t messages_read_ = 0;
  Response writing_;  // the message of the outstanding write; touched only by its writer
  grpc::ByteBuffer write_buffer_;
  std::deque<Response> reliable_;
  std::optional<Response> latest_;
  bool write_in_flight_ = false;
  bool finishing_ = false;
  bool finish_started_ = false;
  bool done_ = false;
  grpc::Status final_status_;
  std::shared_ptr<BidiStream> self_;
};

}  // namespace foresight::server
