#include "server/model_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <exception>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/common/cancel.h"
#include "core/common/clock.h"
#include "core/common/demand.h"
#include "core/model/bundle.h"
#include "core/model/training.h"
#include "server/bidi_stream.h"
#include "server/convert.h"
#include "server/errors.h"
#include "server/log.h"
#include "server/unary_call.h"

namespace foresight::server {
namespace {

using Clock = common::SteadyClock;
using common::MillisecondsSince;

// INVALID_ARGUMENT for an empty or malformed model id in `field`; OK otherwise.
grpc::Status CheckId(const std::string& id, const std::string& field) {
  if (id.empty()) return InvalidField(field, "required");
  if (!ModelStore::IsValidId(id)) {
    return InvalidField(field, Quoted(id) + " is not a valid id ([A-Za-z0-9][A-Za-z0-9._-]{0,63})");
  }
  return grpc::Status::OK;
}

grpc::Status FromStoreResult(const StoreResult& r) {
  switch (r.status) {
    case StoreStatus::kOk:
      return grpc::Status::OK;
    case StoreStatus::kAlreadyExists:
      return grpc::Status(grpc::StatusCode::ALREADY_EXISTS, r.message);
    case StoreStatus::kNotFound:
      return grpc::Status(grpc::StatusCode::NOT_FOUND, r.message);
    case StoreStatus::kIoError:
      return grpc::Status(grpc::StatusCode::INTERNAL, r.message);
  }
  return grpc::Status(grpc::StatusCode::INTERNAL, "unknown store status");
}

// The model a request names, for the log ("" for none).
const std::string& ModelIdOf(const v1::ListModelsRequest&) {
  static const std::string kNone;
  return kNone;
}
template <class Request>
const std::string& ModelIdOf(const Request& request) {
  return request.model_id();
}

void LogCall(const char* method, const grpc::Status& status, Clock::time_point start,
             const std::string& model_id) {
  if (status.ok()) {
    spdlog::debug("event=rpc method={} model_id={} code=OK ms={:.3f}", method, LogValue(model_id),
                  MillisecondsSince(start));
  } else {
    spdlog::info("event=rpc method={} model_id={} code={} ms={:.3f} error={}", method,
                 LogValue(model_id), static_cast<int>(status.error_code()),
                 MillisecondsSince(start), LogValue(status.error_message()));
  }
}

}  // namespace

// One TrainModel call: reads and validates the library on gRPC's threads, trains on the training
// pool, streams progress latest-wins and ends with the stored model.
class TrainStream final : public BidiStream<v1::TrainModelRequest, v1::TrainModelResponse> {
 public:
  TrainStream(grpc::CallbackServerContext* context, ModelServiceImpl* service)
      : BidiStream(context),
        service_(service),
        call_(service->calls_.Enter()),
        request_(service->options_.training),
        start_(Clock::now()) {}

  void Fail(const grpc::Status& status) {
    cancelled_ = true;  // stops a running training within one EM iteration
    // Before the client sees the status, so that it may start again at once.
    ReleaseSlot();
    if (FinishWith(status)) {
      spdlog::info("event=train_failed model_id={} trajectories={} code={} error={}",
                   LogValue(request_.model_id()), request_.trajectories(),
                   static_cast<int>(status.error_code()), LogValue(status.error_message()));
    }
  }

 private:
  void OnRequest(const v1::TrainModelRequest& message) override {
    const grpc::Status available = service_->Availability();
    if (!available.ok()) return Fail(available);
    switch (message.request_case()) {
      case v1::TrainModelRequest::kStart:
        return OnStart(message.start());
      case v1::TrainModelRequest::kTrajectory: {
        if (!request_.started()) {
          return Fail(
              grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                           "trajectory before start: the first TrainModel message must be start"));
        }
        const grpc::Status added = request_.Add(message.trajectory());
        if (!added.ok()) Fail(added);
        return;
      }
      case v1::TrainModelRequest::REQUEST_NOT_SET:
        return Fail(InvalidField("request", "one of start or trajectory must be set"));
    }
  }

  void OnStart(const v1::TrainModelStart& start) {
    if (request_.started()) {
      return Fail(grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                               "second start message: start comes once, first"));
    }
    const grpc::Status writable = service_->WriteAvailability();
    if (!writable.ok()) return Fail(writable);
    const grpc::Status valid = request_.Start(start);
    if (!valid.ok()) return Fail(valid);
    if (!request_.model_id().empty() && service_->store_->Contains(request_.model_id())) {
      return Fail(grpc::Status(grpc::StatusCode::ALREADY_EXISTS,
                               "model '" + request_.model_id() + "' already exists"));
    }
    std::atomic_store(&slot_, service_->AcquireTrainingSlot());
    if (!std::atomic_load(&slot_)) {
      return Fail(ErrorWithReason(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                  "the server already runs its maximum of " +
                                      std::to_string(service_->options_.max_trainings) +
                                      " concurrent trainings; retry later",
                                  "TRAINING_CAP_REACHED"));
    }
    v1::TrainModelResponse ack;
    ack.mutable_progress()->set_stage(v1::TRAINING_STAGE_RECEIVING);
    ack.mutable_progress()->set_classes_total(static_cast<int>(request_.library().classes.size()));
    SendReliable(std::move(ack));
    spdlog::info("event=train_started model_id={} classes={} peer={}",
                 LogValue(request_.model_id()), request_.library().classes.size(),
                 LogValue(context()->peer()));
  }

  void OnReadsDone() override {
    if (!request_.started()) {
      return Fail(grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                               "stream ended before the start message"));
    }
    const grpc::Status complete = request_.Complete();
    if (!complete.ok()) return Fail(complete);
    v1::TrainModelResponse progress;
    progress.mutable_progress()->set_stage(v1::TRAINING_STAGE_FITTING);
    progress.mutable_progress()->set_trajectories_received(request_.trajectories());
    progress.mutable_progress()->set_classes_total(
        static_cast<int>(request_.library().classes.size()));
    SendLatest(std::move(progress));
    std::shared_ptr<TrainStream> self = std::static_pointer_cast<TrainStream>(shared_from_this());
    if (!service_->training_pool_->TrySubmit([self] { self->Train(); })) {
      Fail(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "training pool unavailable"));
    }
  }

  void OnCancelled() override { cancelled_ = true; }

  // The call is over (a training run may still hold the stream; it is no longer a call).
  void OnFinished() override { call_.Release(); }

  // Runs on the training pool. The slot stays taken while the run lasts (even if the call ends
  // first) and is given back before the outcome is sent, so that a client may start its next
  // training as soon as it has seen the status of this one. Whatever fails ends this call only.
  void Train() {
    try {
      TrainAndStore();
    } catch (const std::exception& e) {
      spdlog::error("event=train_internal_error model_id={} seed={} error={}",
                    LogValue(request_.model_id()), request_.params().gmm.seed, LogValue(e.what()));
      Fail(grpc::Status(grpc::StatusCode::INTERNAL,
                        Bounded(std::string("training failed: ") + e.what())));
    }
    ReleaseSlot();
  }

  void TrainAndStore() {
    if (cancelled_ || finishing()) {
      // The call ended while the run was queued (its client saw FITTING already).
      spdlog::info("event=train_cancelled model_id={} ms={:.0f} stage=queued",
                   LogValue(request_.model_id()), MillisecondsSince(start_));
      return;
    }
    const int total = static_cast<int>(request_.library().classes.size());
    std::shared_ptr<const model::MotionModel> trained;
    model::TrainingParams params = request_.params();
    params.cancel = &cancelled_;  // the call's end (client gone, deadline, shutdown) stops the run
    try {
      trained = model::TrainMotionModel(request_.library(), params,
                                        [this](int done, int all, const std::string& what) {
                                          v1::TrainModelResponse progress;
                                          v1::TrainingProgress* p = progress.mutable_progress();
                                          p->set_stage(v1::TRAINING_STAGE_FITTING);
                                          p->set_trajectories_received(request_.trajectories());
                                          p->set_classes_done(done);
                                          p->set_classes_total(all);
                                          p->set_last_class(what);
                                          SendLatest(std::move(progress));
                                        });
    } catch (const Cancelled&) {
      spdlog::info("event=train_cancelled model_id={} ms={:.0f}", LogValue(request_.model_id()),
                   MillisecondsSince(start_));
      return;
    } catch (const std::invalid_argument& e) {
      return Fail(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                               Bounded(std::string("the library cannot be trained: ") + e.what())));
    } catch (const std::exception& e) {
      spdlog::error("event=train_internal_error model_id={} seed={} error={}",
                    LogValue(request_.model_id()), request_.params().gmm.seed, LogValue(e.what()));
      return Fail(grpc::Status(grpc::StatusCode::INTERNAL,
                               Bounded(std::string("training failed: ") + e.what())));
    }
    if (cancelled_ || finishing()) {
      spdlog::info("event=train_discarded model_id={} reason=call_ended",
                   LogValue(request_.model_id()));
      return;
    }
    v1::TrainModelResponse saving;
    saving.mutable_progress()->set_stage(v1::TRAINING_STAGE_SAVING);
    saving.mutable_progress()->set_trajectories_received(request_.trajectories());
    saving.mutable_progress()->set_classes_done(total);
    saving.mutable_progress()->set_classes_total(total);
    SendLatest(std::move(saving));

    const std::string id = request_.model_id().empty()
                               ? ModelStore::ContentId(model::SerializeBundle(*trained))
                               : request_.model_id();
    const StoreResult stored = service_->store_->Add(id, trained);
    // The run is over: give the slot back before the client sees the outcome.
    ReleaseSlot();
    if (stored.status != StoreStatus::kOk) {
      if (stored.status == StoreStatus::kIoError) {
        spdlog::error("event=store_failed model_id={} error={}", LogValue(id),
                      LogValue(stored.message));
      }
      return Fail(FromStoreResult(stored));
    }
    v1::TrainModelResponse done;
    ToProto(*stored.model, done.mutable_model());
    SendReliable(std::move(done));
    FinishWith(grpc::Status::OK, /*flush=*/true);
    spdlog::info(
        "event=model_trained model_id={} classes={} trajectories={} postures={} seed={} ms={:.0f} "
        "file={}",
        LogValue(id), total, request_.trajectories(), request_.postures(),
        request_.params().gmm.seed, MillisecondsSince(start_), LogValue(stored.model->path));
  }

  // Gives the training slot back (idempotent; the call's threads and the training run may both
  // get here).
  void ReleaseSlot() { std::atomic_store(&slot_, std::shared_ptr<void>()); }

  ModelServiceImpl* const service_;
  CallCounter::Scope call_;
  TrainingRequest request_;
  const Clock::time_point start_;
  std::shared_ptr<void> slot_;
  std::atomic<bool> cancelled_{false};
};

ModelServiceImpl::ModelServiceImpl(ModelStore* store, WorkerPool* io_pool,
                                   WorkerPool* training_pool, ModelServiceOptions options)
    : store_(store), io_pool_(io_pool), training_pool_(training_pool), options_(options) {}

ModelServiceImpl::~ModelServiceImpl() = default;

grpc::Status ModelServiceImpl::Availability() const {
  if (shutting_down_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down");
  if (!ready_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is loading its models");
  return grpc::Status::OK;
}

grpc::Status ModelServiceImpl::WriteAvailability() const {
  grpc::Status status = Availability();
  if (status.ok() && !store_readable_) {
    status = grpc::Status(grpc::StatusCode::UNAVAILABLE,
                          "this server cannot read its models directory; retry (another replica "
                          "may serve the call)");
  }
  return status;
}

std::shared_ptr<void> ModelServiceImpl::AcquireTrainingSlot() {
  return AcquireSlot(trainings_, options_.max_trainings);
}

void ModelServiceImpl::BeginShutdown() {
  shutting_down_ = true;
  std::vector<std::shared_ptr<TrainStream>> live;
  {
    std::lock_guard<std::mutex> lock(streams_mutex_);
    for (const std::weak_ptr<TrainStream>& w : streams_) {
      if (std::shared_ptr<TrainStream> s = w.lock()) live.push_back(std::move(s));
    }
    streams_.clear();
  }
  for (const std::shared_ptr<TrainStream>& s : live) {
    s->Fail(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"));
  }
}

template <class Request, class Response, class Body>
grpc::ServerUnaryReactor* ModelServiceImpl::AnswerNow(const char* method, bool writes,
                                                      grpc::CallbackServerContext* context,
                                                      const grpc::ByteBuffer* request,
                                                      grpc::ByteBuffer* response,
                                                      const Body& body) {
  return ServeUnary<Request, Response>(
      context, request, response,
      [this, method, writes, &body](const std::shared_ptr<UnaryCall<Request, Response>>& call) {
        const Clock::time_point start = Clock::now();
        CallCounter::Scope counted = calls_.Enter();
        grpc::Status status = writes ? WriteAvailability() : Availability();
        if (status.ok()) status = body(call->request, &call->response);
        LogCall(method, status, start, ModelIdOf(call->request));
        call->Finish(status);
      });
}

grpc::ServerUnaryReactor* ModelServiceImpl::ListModels(grpc::CallbackServerContext* context,
                                                       const grpc::ByteBuffer* request,
                                                       grpc::ByteBuffer* response) {
  return AnswerNow<v1::ListModelsRequest, v1::ListModelsResponse>(
      "ListModels", /*writes=*/false, context, request, response,
      [this](const v1::ListModelsRequest&, v1::ListModelsResponse* out) {
        for (const StoredModel& m : store_->List()) ToProto(m, out->add_models());
        return grpc::Status::OK;
      });
}

grpc::ServerUnaryReactor* ModelServiceImpl::GetModel(grpc::CallbackServerContext* context,
                                                     const grpc::ByteBuffer* request,
                                                     grpc::ByteBuffer* response) {
  return AnswerNow<v1::GetModelRequest, v1::GetModelResponse>(
      "GetModel", /*writes=*/false, context, request, response,
      [this](const v1::GetModelRequest& r, v1::GetModelResponse* out) {
        grpc::Status status = CheckId(r.model_id(), "model_id");
        if (!status.ok()) return status;
        const std::optional<StoredModel> m = store_->Find(r.model_id());
        if (!m) {
          return grpc::Status(grpc::StatusCode::NOT_FOUND,
                              "model '" + r.model_id() + "' not found");
        }
        ToProto(*m, out->mutable_model());
        return grpc::Status::OK;
      });
}

grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* ModelServiceImpl::TrainModel(
    grpc::CallbackServerContext* context) {
  auto stream = std::make_shared<TrainStream>(context, this);
  {
    std::lock_guard<std::mutex> lock(streams_mutex_);
    streams_.erase(std::remove_if(streams_.begin(), streams_.end(),
                                  [](const std::weak_ptr<TrainStream>& w) { return w.expired(); }),
                   streams_.end());
    streams_.push_back(stream);
  }
  if (shutting_down_)
    stream->Fail(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"));
  return BidiStream<v1::TrainModelRequest, v1::TrainModelResponse>::Start(std::move(stream));
}

grpc::Status ModelServiceImpl::Upload(const v1::UploadModelRequest& request,
                                      v1::UploadModelResponse* response) {
  std::shared_ptr<const model::MotionModel> parsed;
  try {
    parsed = model::ParseBundle(request.bundle(), "bundle");
  } catch (const InternalError& e) {
    spdlog::error("event=upload_internal_error model_id={} error={}", LogValue(request.model_id()),
                  LogValue(e.what()));
    return grpc::Status(grpc::StatusCode::INTERNAL,
                        Bounded(std::string("bundle check failed: ") + e.what()));
  } catch (const std::exception& e) {
    return InvalidField("bundle", e.what());
  }
  const std::string id =
      request.model_id().empty() ? ModelStore::ContentId(request.bundle()) : request.model_id();
  const StoreResult stored = store_->Add(id, std::move(parsed));
  if (stored.status != StoreStatus::kOk) {
    if (stored.status == StoreStatus::kIoError) {
      spdlog::error("event=store_failed model_id={} error={}", LogValue(id),
                    LogValue(stored.message));
    }
    return FromStoreResult(stored);
  }
  ToProto(*stored.model, response->mutable_model());
  spdlog::info("event=model_uploaded model_id={} bytes={} file={}", LogValue(id),
               request.bundle().size(), LogValue(stored.model->path));
  return grpc::Status::OK;
}

grpc::ServerUnaryReactor* ModelServiceImpl::UploadModel(grpc::CallbackServerContext* context,
                                                        const grpc::ByteBuffer* request,
                                                        grpc::ByteBuffer* response) {
  using Call = UnaryCall<v1::UploadModelRequest, v1::UploadModelResponse>;
  return ServeUnary<v1::UploadModelRequest, v1::UploadModelResponse>(
      context, request, response, [this](const std::shared_ptr<Call>& call) {
        const Clock::time_point start = Clock::now();
        CallCounter::Scope counted = calls_.Enter();
        const v1::UploadModelRequest& r = call->request;
        grpc::Status status = WriteAvailability();
        if (status.ok() && !r.model_id().empty()) status = CheckId(r.model_id(), "model_id");
        if (status.ok() && r.bundle().empty()) status = InvalidField("bundle", "required");
        if (status.ok() && !r.model_id().empty() && store_->Contains(r.model_id())) {
          status = grpc::Status(grpc::StatusCode::ALREADY_EXISTS,
                                "model '" + r.model_id() + "' already exists");
        }
        if (!status.ok()) {
          LogCall("UploadModel", status, start, r.model_id());
          return call->Finish(status);
        }
        // Parsing and the fsync'ed write may take a while: keep them off gRPC's callback threads.
        auto held = std::make_shared<CallCounter::Scope>(std::move(counted));
        const bool queued = io_pool_->TrySubmit([this, call, start, held] {
          grpc::Status result;
          try {
            result = Upload(call->request, &call->response);
          } catch (const std::exception& e) {  // an I/O or allocation failure: this call only
            spdlog::error("event=upload_internal_error model_id={} error={}",
                          LogValue(call->request.model_id()), LogValue(e.what()));
            result = grpc::Status(grpc::StatusCode::INTERNAL,
                                  Bounded(std::string("upload failed: ") + e.what()));
          }
          LogCall("UploadModel", result, start, call->request.model_id());
          call->Finish(result);
        });
        if (!queued) {
          status = grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                "server busy: too many uploads in progress");
          LogCall("UploadModel", status, start, r.model_id());
          call->Finish(status);
        }
      });
}

grpc::ServerUnaryReactor* ModelServiceImpl::DeleteModel(grpc::CallbackServerContext* context,
                                                        const grpc::ByteBuffer* request,
                                                        grpc::ByteBuffer* response) {
  return AnswerNow<v1::DeleteModelRequest, v1::DeleteModelResponse>(
      "DeleteModel", /*writes=*/true, context, request, response,
      [this](const v1::DeleteModelRequest& r, v1::DeleteModelResponse*) {
        grpc::Status valid = CheckId(r.model_id(), "model_id");
        if (!valid.ok()) return valid;
        grpc::Status status = FromStoreResult(store_->Remove(r.model_id()));
        if (status.ok()) spdlog::info("event=model_deleted model_id={}", LogValue(r.model_id()));
        return status;
      });
}

}  // namespace foresight::server
