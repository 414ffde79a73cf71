#include "server/occupancy_stream.h"

#include <utility>

namespace foresight::server {

OccupancyMessage OccupancyStreamEncoder::Encode(int64_t tick,
                                                const occupancy::OccupancySnapshot& snapshot,
                                                const occupancy::OccupancyPredictor& field,
                                                bool replaced_unsent) {
  if (replaced_unsent) {
    // The replaced message never reached the client: it still holds what it held before.
    held_ = std::move(before_last_);
    has_held_ = has_before_last_;
    if (last_was_keyframe_) force_keyframe_ = true;
  }
  before_last_ = held_;
  has_before_last_ = has_held_;
  const bool keyframe =
      !has_held_ || force_keyframe_ || tick - last_keyframe_tick_ >= params_.keyframe_interval;
  OccupancyMessage out;
  out.keyframe = keyframe;
  out.threshold = snapshot.threshold;
  if (keyframe) {
    out.base_version = 0;
    out.version = snapshot.version;
    out.voxels = snapshot.voxels;
    held_ = snapshot;
    last_keyframe_tick_ = tick;
    force_keyframe_ = false;
  } else {
    occupancy::OccupancyDelta delta = field.Delta(held_, params_.epsilon);
    occupancy::ApplyDelta(delta, &held_);
    out.base_version = delta.from_version;
    out.version = delta.to_version;
    out.voxels = std::move(delta.changes);
  }
  last_was_keyframe_ = keyframe;
  has_held_ = true;
  return out;
}

}  // namespace foresight::server
