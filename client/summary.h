#pragma once

#include <ostream>

#include "core/model/motion_model.h"
#include "core/motion/library.h"
#include "core/prediction/calibration.h"

namespace foresight::client {

// Prints a model's provenance, grid, classifier (experts and calibration) and one row per class
// (trajectories used and skipped, components, EM iterations, final mean log-likelihood,
// swept-volume voxels).
void PrintModelSummary(const model::MotionModel& model, std::ostream& out);

// Prints what loading `library` left out (corrupt trajectories) and how its keypoint recordings
// were fitted (frames fitted, mean residual, body scale; one line per file, then their totals).
void PrintLibraryNotes(const motion::MotionLibrary& library, std::ostream& out);

// Prints a posterior calibration as one line: its formula, key and knots (n, a, e).
void PrintCalibration(const prediction::Calibration& calibration, std::ostream& out);

}  // namespace foresight::client
