#pragma once

#include <cstdint>
#include <vector>

#include "core/occupancy/occupancy_predictor.h"
#include "core/occupancy/voxel_probability.h"

namespace foresight::server {

// How a session streams its predicted occupancy (OccupancyStreamOptions).
struct OccupancyStreamParams {
  float threshold = 0.05f;     // voxels below this probability are not sent, (0, 1]
  float epsilon = 0.01f;       // a voxel is resent when it changed by more than this, [0, 1)
  int keyframe_interval = 50;  // ticks between unrequested keyframes, [1, 100000]
};

// One tick's occupancy as the client receives it (OccupancyUpdate): the whole set (keyframe) or
// the changes to the set the client holds at `base_version` (delta).
struct OccupancyMessage {
  bool keyframe = false;
  uint64_t base_version = 0;  // the version a delta applies to; 0 for a keyframe
  uint64_t version = 0;       // the version of the set after applying the message
  float threshold = 0.f;      // probability below which voxels are not held
  // Strictly increasing index; in a delta, a probability below `threshold` removes the voxel.
  std::vector<occupancy::VoxelProbability> voxels;
};

// The keyframe/delta state machine of one session's occupancy stream. It tracks what the client
// holds, assuming the latest message reaches it; when that message is replaced unsent
// (latest-wins delivery), the next one is built against what the client held before it.
// A message is a keyframe on the first tick, `keyframe_interval` ticks after the last keyframe,
// after RequestKeyframe, and when the replaced unsent message was a keyframe (the client never
// got it); otherwise it is a delta, also right after a skip (rebased, not a forced keyframe).
// Not thread-safe: one thread at a time (the session's drain task).
class OccupancyStreamEncoder {
 public:
  explicit OccupancyStreamEncoder(const OccupancyStreamParams& params) : params_(params) {}

  // The next message carries a keyframe.
  void RequestKeyframe() { force_keyframe_ = true; }

  // The message for tick `tick` (1 for the first, increasing), whose occupancy is `snapshot`
  // (taken from `field` at params.threshold, at field's current version). `replaced_unsent`: the
  // previous message was replaced before it was sent, so the client never received it.
  [[nodiscard]] OccupancyMessage Encode(int64_t tick, const occupancy::OccupancySnapshot& snapshot,
                                        const occupancy::OccupancyPredictor& field,
                                        bool replaced_unsent);

  // What the client holds once the latest message reaches it (empty before the first).
  [[nodiscard]] const occupancy::OccupancySnapshot& held() const { return held_; }

 private:
  OccupancyStreamParams params_;
  // What the client holds (assuming the latest message arrives) and what it held before that.
  occupancy::OccupancySnapshot held_;
  occupancy::OccupancySnapshot before_last_;
  bool has_held_ = false;
  bool has_before_last_ = false;
  bool last_was_keyframe_ = false;
  bool force_keyframe_ = false;
  int64_t last_keyframe_tick_ = 0;
};

}  // namespace foresight::server
