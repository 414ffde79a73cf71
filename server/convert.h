#pragma once

#include <optional>
#include <string>

#include "core/occupancy/grid_spec.h"
#include "foresight/v1/geometry.pb.h"
#include "foresight/v1/model_service.pb.h"
#include "server/errors.h"
#include "server/model_store.h"

namespace foresight::server {

// Conversions between the API's messages and core types. They copy and check shapes and
// ranges; all math stays in core/.

void ToProto(const occupancy::GridSpec& grid, v1::GridSpec* out);

// The grid a message describes, or nullopt after adding a violation under `field` (e.g.
// "start.options.grid") for a missing origin, non-finite values, non-positive sizes or more than
// 2^31 voxels.
[[nodiscard]] std::optional<occupancy::GridSpec> FromProto(const v1::GridSpec& grid,
                                                           const std::string& field,
                                                           FieldViolations* violations);

// Everything the API says about a stored model.
void ToProto(const StoredModel& stored, v1::Model* out);

}  // namespace foresight::server
