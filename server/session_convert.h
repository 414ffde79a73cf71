#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/planning/replanner.h"
#include "core/planning/scene.h"
#include "core/session/session.h"
#include "foresight/v1/planning_service.pb.h"
#include "server/model_store.h"
#include "server/occupancy_stream.h"
#include "server/session_settings.h"

namespace foresight::server {

// The session's messages filled from core results. They copy; no math.

// SessionStarted: the session's id, model, scene (its name and frames), robot (joints and
// limits), tasks (scene goals filled in) and every setting in force.
void FillSessionStarted(const std::string& session_id, const StoredModel& model,
                        const std::string& scene_name, const planning::Scene& scene,
                        const planning::RobotModel& robot,
                        const std::vector<planning::ReplannerTask>& tasks,
                        const SessionSettings& settings, v1::SessionStarted* out);

// Where the scene puts the recording frame, the person, the robot base and the workspace (W).
void ToProto(const planning::Scene& scene, v1::SceneFrames* out);

// The scene as the API describes it, id `scene_id`; Scene.json is left to the caller.
void ToProto(const planning::Scene& scene, const std::string& scene_id, v1::Scene* out);

// What a TickUpdate reports beside the core tick: the client's messages folded in so far.
struct TickCounters {
  uint64_t last_seq = 0;        // highest SessionRequest.seq folded in
  uint64_t poses_received = 0;  // poses folded in (a resumed session's history included)
  uint64_t tick_offset = 0;     // ticks of the session this one resumes: TickUpdate.tick goes on
};

// A core trajectory as the API carries it: its points' times from `start_s` (session clock),
// positions, velocities and accelerations, copied.
void ToProto(const planning::TimedTrajectory& trajectory, double start_s,
             const std::vector<std::string>& joint_names, v1::RobotTrajectory* out);

// Everything of a TickUpdate but the occupancy, the skip and overrun counts and the timings: the
// tick's number, time, posterior, every task's cost, the best task's executable trajectory (core's
// timed trajectory from the tick's time; unset when no task has one) and the robot's state
// (position and velocity at the tick).
void FillTickUpdate(const session::SessionTick& tick, const TickCounters& counters,
                    const std::vector<std::string>& joint_names, v1::TickUpdate* out);

// The OccupancyUpdate of an encoded occupancy message.
void ToProto(const OccupancyMessage& message, v1::OccupancyUpdate* out);

}  // namespace foresight::server
