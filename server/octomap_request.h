#pragma once

#include <grpcpp/support/status.h>

#include <cstdint>
#include <string>

#include "core/occupancy/grid_spec.h"
#include "core/occupancy/occupancy_predictor.h"
#include "core/occupancy/octomap_export.h"
#include "foresight/v1/planning_service.pb.h"

namespace foresight::server {

// An OctoMap export request (GetOccupancy, or SessionRequest.octomap on the stream), validated.
struct OctomapChoice {
  occupancy::OctomapFormat format = occupancy::OctomapFormat::kBinary;
  v1::OctomapFormat format_proto = v1::OCTOMAP_FORMAT_BINARY;
  occupancy::OctomapExportParams params;
};

// Validates a requested format and occupancy threshold into `out`: INVALID_ARGUMENT naming
// `prefix`format / `prefix`occupancy_threshold for an unknown format or a threshold outside
// (0, 1) (0 = the default).
[[nodiscard]] grpc::Status ParseOctomapChoice(v1::OctomapFormat format, float threshold,
                                              const std::string& prefix, OctomapChoice* out);

// One tick's occupancy serialized as `choice` asks, with its tick, grid and voxel count. Throws
// what occupancy::SerializeOctomap throws.
void ExportOctomap(const occupancy::GridSpec& grid, const occupancy::OccupancySnapshot& snapshot,
                   uint64_t tick, const OctomapChoice& choice, v1::GetOccupancyResponse* out);

}  // namespace foresight::server
