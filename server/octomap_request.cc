#include "server/octomap_request.h"

#include <cmath>

#include "server/convert.h"
#include "server/errors.h"

namespace foresight::server {

// Validates a requested format and occupancy threshold (fields named after `prefix`).
grpc::Status ParseOctomapChoice(v1::OctomapFormat format, float threshold,
                                const std::string& prefix, OctomapChoice* out) {
  FieldViolations v;
  switch (format) {
    case v1::OCTOMAP_FORMAT_UNSPECIFIED:
    case v1::OCTOMAP_FORMAT_BINARY:
      break;
    case v1::OCTOMAP_FORMAT_FULL:
      out->format = occupancy::OctomapFormat::kFull;
      out->format_proto = v1::OCTOMAP_FORMAT_FULL;
      break;
    default:
      v.Add(prefix + "format", "unknown format " + std::to_string(format));
  }
  if (threshold != 0.f) {
    if (!(std::isfinite(threshold) && threshold > out->params.clamping_min &&
          threshold < out->params.clamping_max)) {
      v.Add(prefix + "occupancy_threshold", "must be in (0, 1), got " + std::to_string(threshold));
    } else {
      out->params.occupancy_threshold = threshold;
    }
  }
  return v.empty() ? grpc::Status::OK : v.ToStatus();
}

// Serializes one tick's occupancy as `choice` asks. Throws what SerializeOctomap throws.
void ExportOctomap(const occupancy::GridSpec& grid, const occupancy::OccupancySnapshot& snapshot,
                   uint64_t tick, const OctomapChoice& choice, v1::GetOccupancyResponse* out) {
  out->set_octomap(
      occupancy::SerializeOctomap(grid, snapshot.voxels, choice.format, choice.params));
  out->set_format(choice.format_proto);
  out->set_tick(tick);
  ToProto(grid, out->mutable_grid());
  out->set_voxel_count(static_cast<int64_t>(snapshot.voxels.size()));
}

}  // namespace foresight::server
