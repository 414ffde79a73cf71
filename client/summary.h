#pragma once

#include <ostream>

#include "core/model/motion_model.h"

namespace foresight::client {

// Prints a model's provenance, grid and one row per class (trajectories used and skipped,
// components, EM iterations, final mean log-likelihood, swept-volume voxels).
void PrintModelSummary(const model::MotionModel& model, std::ostream& out);

}  // namespace foresight::client
