// Fuzz target: the conversion of a planning session's messages into core settings and inputs, as
// PlanningService.Session does on arrival. The input is a sequence of length-delimited
// foresight.v1.SessionRequest messages (protobuf's writeDelimitedTo framing): a start is
// validated (ParseSessionStart with the server's default tick cap, then converted to the core
// planner's parameters and echoed back as SessionStarted fields; an inline scene_json is parsed),
// a pose and a robot state are checked as the stream checks them. Nothing may crash; refusals are
// statuses or std::invalid_argument.
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/util/delimited_message_util.h>

#include <cstddef>
#include <cstdint>
#include <stdexcept>

#include "core/planning/scene.h"
#include "foresight/v1/planning_service.pb.h"
#include "server/session_settings.h"

namespace server = foresight::server;
namespace v1 = foresight::v1;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  google::protobuf::io::ArrayInputStream input(data, static_cast<int>(size));
  constexpr int kMaxMessages = 64;  // bounds one input's work
  for (int i = 0; i < kMaxMessages; ++i) {
    v1::SessionRequest request;
    bool clean_eof = false;
    if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&request, &input, &clean_eof)) {
      break;
    }
    switch (request.request_case()) {
      case v1::SessionRequest::kStart: {
        server::SessionSettings settings;
        const grpc::Status status = server::ParseSessionStart(request.start(), &settings);
        if (status.ok()) {
          (void)server::ToReplannerParams(settings);
          v1::PlannerParameters planner;
          server::ToProto(settings.planner, &planner);
          v1::OccupancyStreamOptions stream;
          server::ToProto(settings.occupancy, &stream);
        }
        if (!request.start().scene_json().empty()) {
          try {
            (void)foresight::planning::ParseScene(request.start().scene_json(), "start.scene_json",
                                                  "/nonexistent");
          } catch (const std::invalid_argument&) {
            // Refused scene.
          }
        }
        break;
      }
      case v1::SessionRequest::kPose:
        (void)server::CheckPose(request.pose(), "pose");
        break;
      case v1::SessionRequest::kRobotState:
        (void)server::CheckRobotState(request.robot_state(), "robot_state");
        break;
      default:
        break;
    }
  }
  return 0;
}
