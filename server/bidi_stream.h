#pragma once

#include <grpcpp/grpcpp.h>

#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <utility>

namespace foresight::server {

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
//
// Create with Start(std::make_shared<Derived>(...)) from the service method and return the raw
// pointer to gRPC.
template <class Request, class Response>
class BidiStream : public grpc::ServerBidiReactor<Request, Response>,
                   public std::enable_shared_from_this<BidiStream<Request, Response>> {
 public:
  // Keeps `stream` alive until its call is done and starts reading. Returns the reactor for gRPC.
  template <class Derived>
  static grpc::ServerBidiReactor<Request, Response>* Start(std::shared_ptr<Derived> stream) {
    BidiStream* base = stream.get();
    base->self_ = std::move(stream);
    base->StartRead(&base->request_);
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
      if (!context_->IsCancelled()) OnReadsDone();
      return;
    }
    OnRequest(request_);
    if (!finishing()) this->StartRead(&request_);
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
    OnCancelled();
    FinishWith(grpc::Status(grpc::StatusCode::CANCELLED, "call cancelled"));
  }

  void OnDone() override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
      reliable_.clear();
      latest_.reset();
    }
    OnFinished();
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
    this->StartWrite(&writing_);
  }

  grpc::CallbackServerContext* const context_;
  mutable std::mutex mutex_;
  Request request_;
  Response writing_;  // the message of the outstanding write; touched only by its writer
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
