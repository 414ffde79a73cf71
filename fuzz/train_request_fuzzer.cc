// Fuzz target: the assembly of a TrainModel stream into a motion library and training settings
// (server::TrainingRequest), as ModelService.TrainModel does message by message. The input is a
// sequence of length-delimited foresight.v1.TrainModelRequest messages; the first must be a start.
// Nothing may crash; every refusal is a status.
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/util/delimited_message_util.h>

#include <cstddef>
#include <cstdint>

#include "foresight/v1/model_service.pb.h"
#include "server/training_request.h"

namespace v1 = foresight::v1;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  google::protobuf::io::ArrayInputStream input(data, static_cast<int>(size));
  foresight::server::TrainingLimits limits;
  limits.max_postures = 100000;
  limits.max_trajectories = 1000;
  foresight::server::TrainingRequest training(limits);
  constexpr int kMaxMessages = 256;  // bounds one input's work
  for (int i = 0; i < kMaxMessages; ++i) {
    v1::TrainModelRequest request;
    bool clean_eof = false;
    if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&request, &input, &clean_eof)) {
      break;
    }
    grpc::Status status;
    if (!training.started()) {
      if (!request.has_start()) return 0;  // the service ends such a stream
      status = training.Start(request.start());
    } else if (request.has_trajectory()) {
      status = training.Add(request.trajectory());
    } else {
      return 0;  // a second start or an empty message ends the stream
    }
    if (!status.ok()) return 0;
  }
  if (training.started()) (void)training.Complete();
  return 0;
}
