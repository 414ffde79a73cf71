#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <vector>

#include "foresight/v1/model_service.grpc.pb.h"
#include "server/call_counter.h"
#include "server/model_store.h"
#include "server/training_request.h"
#include "server/worker_pool.h"

namespace foresight::server {

class TrainStream;

// Settings of the ModelService.
struct ModelServiceOptions {
  int max_trainings = 1;    // TrainModel calls holding a training slot at once (>= 1)
  TrainingLimits training;  // per-call library bounds and training threads
};

// foresight.v1.ModelService over a ModelStore. Unary calls run on gRPC's callback threads when
// they are cheap (list, get, delete) and on `io_pool` when they parse or write bundles (upload);
// TrainModel streams are validated on gRPC's threads and trained on `training_pool`, which must
// have at least options.max_trainings threads. Thread-safe.
// Every method is registered raw (bytes in, bytes out) so that the server parses the messages
// itself and answers a malformed one with INVALID_ARGUMENT (unary_call.h, bidi_stream.h).
using ModelServiceBase = v1::ModelService::WithRawCallbackMethod_ListModels<
    v1::ModelService::WithRawCallbackMethod_GetModel<
        v1::ModelService::WithRawCallbackMethod_TrainModel<
            v1::ModelService::WithRawCallbackMethod_UploadModel<
                v1::ModelService::WithRawCallbackMethod_DeleteModel<v1::ModelService::Service>>>>>;

class ModelServiceImpl final : public ModelServiceBase {
 public:
  ModelServiceImpl(ModelStore* store, WorkerPool* io_pool, WorkerPool* training_pool,
                   ModelServiceOptions options);
  ~ModelServiceImpl() override;

  // Whether the models are loaded; until then every call is UNAVAILABLE.
  void SetReady(bool ready) { ready_ = ready; }
  // Whether the models directory could be read at the last scan; while it cannot, the calls that
  // write or delete models are UNAVAILABLE (another replica may serve them), reads go on.
  void SetStoreReadable(bool readable) { store_readable_ = readable; }
  // From now on every call is UNAVAILABLE, and live TrainModel streams end with UNAVAILABLE
  // (their training, if running, is discarded).
  void BeginShutdown();
  // RPCs still being handled (unary calls not yet finished, TrainModel streams not yet done).
  [[nodiscard]] int active_calls() const { return calls_.active(); }

  grpc::ServerUnaryReactor* ListModels(grpc::CallbackServerContext* context,
                                       const grpc::ByteBuffer* request,
                                       grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* GetModel(grpc::CallbackServerContext* context,
                                     const grpc::ByteBuffer* request,
                                     grpc::ByteBuffer* response) override;
  grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* TrainModel(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* UploadModel(grpc::CallbackServerContext* context,
                                        const grpc::ByteBuffer* request,
                                        grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* DeleteModel(grpc::CallbackServerContext* context,
                                        const grpc::ByteBuffer* request,
                                        grpc::ByteBuffer* response) override;

 private:
  friend class TrainStream;

  // OK, or UNAVAILABLE while the models load or the server shuts down.
  [[nodiscard]] grpc::Status Availability() const;
  // Availability(), and UNAVAILABLE while the models directory cannot be read.
  [[nodiscard]] grpc::Status WriteAvailability() const;
  // A training slot, released when the last holder drops it; null when all are taken.
  [[nodiscard]] std::shared_ptr<void> AcquireTrainingSlot();
  grpc::Status Upload(const v1::UploadModelRequest& request, v1::UploadModelResponse* response);
  // Serves a unary call answered on gRPC's thread: counted, UNAVAILABLE while the service is
  // (WriteAvailability for a call that `writes`), else body(request, &response)'s status; logged.
  template <class Request, class Response, class Body>
  grpc::ServerUnaryReactor* AnswerNow(const char* method, bool writes,
                                      grpc::CallbackServerContext* context,
                                      const grpc::ByteBuffer* request, grpc::ByteBuffer* response,
                                      const Body& body);

  ModelStore* const store_;
  WorkerPool* const io_pool_;
  WorkerPool* const training_pool_;
  const ModelServiceOptions options_;
  CallCounter calls_;
  std::atomic<bool> ready_{false};
  std::atomic<bool> store_readable_{true};
  std::atomic<bool> shutting_down_{false};
  std::shared_ptr<std::atomic<int>> trainings_ = std::make_shared<std::atomic<int>>(0);
  std::mutex streams_mutex_;
  std::vector<std::weak_ptr<TrainStream>> streams_;  // live TrainModel calls
};

}  // namespace foresight::server
