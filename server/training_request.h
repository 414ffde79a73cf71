#pragma once

#include <grpcpp/support/status.h>

#include <cstdint>
#include <string>
#include <vector>

#include "core/model/training.h"
#include "core/motion/library.h"
#include "foresight/v1/model_service.pb.h"

namespace foresight::server {

// Bounds on what one TrainModel stream may send, and the server-side training settings.
struct TrainingLimits {
  int64_t max_postures = 1000000;  // postures of all trajectories together
  int max_trajectories = 100000;   // trajectories per library
  int threads = 1;                 // model::TrainingParams::threads of every run
  // Memory one call may take, bytes: the library as received plus what training it needs
  // (model::EstimateTrainingBytes), e.g. 1000 trajectories at 10000 samples each need about 12 GB.
  double max_memory_bytes = 1024.0 * 1024.0 * 1024.0;
};

// Assembles a motion library and training settings from the messages of one TrainModel stream,
// validating each as it arrives. Errors are INVALID_ARGUMENT with a BadRequest detail naming the
// field ("start.options.components", "trajectory.positions[37]", ...), or RESOURCE_EXHAUSTED past
// the limits. Not thread-safe (one stream reads one message at a time).
class TrainingRequest {
 public:
  explicit TrainingRequest(const TrainingLimits& limits) : limits_(limits) {}

  [[nodiscard]] bool started() const { return started_; }
  // The first message. Requires !started().
  [[nodiscard]] grpc::Status Start(const v1::TrainModelStart& start);
  // One trajectory. Requires started().
  [[nodiscard]] grpc::Status Add(const v1::TrainingTrajectory& trajectory);
  // Checks the library is complete (every class has a trajectory). Requires started().
  [[nodiscard]] grpc::Status Complete() const;

  // The requested model id ("" = let the server assign one).
  const std::string& model_id() const { return model_id_; }
  const model::TrainingParams& params() const { return params_; }
  const motion::MotionLibrary& library() const { return library_; }
  int trajectories() const { return trajectories_; }
  int64_t postures() const { return postures_; }
  // The memory the library received so far and its training need, bytes (see TrainingLimits).
  [[nodiscard]] double memory_bytes() const;

 private:
  TrainingLimits limits_;
  bool started_ = false;
  std::string model_id_;
  model::TrainingParams params_;
  motion::MotionLibrary library_;
  int trajectories_ = 0;
  int64_t postures_ = 0;
  std::vector<int64_t> per_class_;  // trajectories received per class
};

}  // namespace foresight::server
