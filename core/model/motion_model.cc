#include "core/model/motion_model.h"

#include <sstream>
#include <stdexcept>

namespace foresight::model {
namespace {

bool CalibrationNeedsProgress(const ModelInfo& info) {
  return info.calibration.calibrated &&
         info.calibration.key == prediction::CalibrationKey::kProgress;
}

}  // namespace

void CheckModelGrid(const occupancy::GridSpec& grid) {
  grid.Validate();
  const double voxels = static_cast<double>(grid.dims.x()) * grid.dims.y() * grid.dims.z();
  if (voxels > kMaxModelVoxels) {
    std::ostringstream msg;
    msg << "the model's voxel grid has " << grid.dims.x() << " x " << grid.dims.y() << " x "
        << grid.dims.z() << " voxels of " << grid.voxel_size << " m, more than the limit of "
        << kMaxModelVoxels << "; use larger voxels (or postures that span less space)";
    throw std::invalid_argument(msg.str());
  }
}

MotionModel::MotionModel(ModelInfo info, const motion::HumanModelParams& human,
                         occupancy::GridSpec grid, std::vector<ClassModel> classes)
    : info_(std::move(info)), human_(human), grid_(std::move(grid)), classes_(std::move(classes)) {
  CheckModelGrid(grid_);
  const ClassifierConfig& k = info_.classifier;
  ValidateClassifierConfig(k);
  if (!(k.time_scale > 0.0) || !(k.chain.nominal_postures > 0.0) || !(k.speed.index_rate > 0.0)) {
    throw std::invalid_argument(
        "the classifier's time scale, chain nominal postures and speed index rate must be "
        "measured (> 0), got " +
        std::to_string(k.time_scale) + ", " + std::to_string(k.chain.nominal_postures) + " and " +
        std::to_string(k.speed.index_rate));
  }
  if (CalibrationNeedsProgress(info_) && !(k.progress_step > 0.0)) {
    throw std::invalid_argument("a calibration keyed on progress needs a progress step > 0");
  }
  if (classes_.size() < 2) {
    throw std::invalid_argument("a motion model needs at least 2 classes, got " +
                                std::to_string(classes_.size()));
  }
  for (const ClassModel& c : classes_) {
    if (!c.gmm || c.gmm->dim() != 1 + motion::kHumanDof) {
      throw std::invalid_argument("class '" + c.name +
                                  "': GMM must be over [time, 12 DoF] (13 dims), got " +
                                  std::to_string(c.gmm ? c.gmm->dim() : 0));
    }
    if (!c.classifier_gmm || c.classifier_gmm->dim() != 1 + motion::kHumanDof) {
      throw std::invalid_argument("class '" + c.name + "': classifier GMM must have 13 dims, got " +
                                  std::to_string(c.classifier_gmm ? c.classifier_gmm->dim() : 0));
    }
    if (c.hand_gmm && c.hand_gmm->dim() != 4) {
      throw std::invalid_argument("class '" + c.name +
                                  "': hand GMM must be over [time, hand displacement] (4 dims), "
                                  "got " +
                                  std::to_string(c.hand_gmm->dim()));
    }
    if (info_.classifier.hand_weight > 0.0 && !c.hand_gmm) {
      throw std::invalid_argument("class '" + c.name +
                                  "': the classifier weighs a hand expert but the class has no "
                                  "hand GMM");
    }
    if (c.regressed_q.rows() != motion::kHumanDof || c.regressed_q.cols() < 2) {
      throw std::invalid_argument(
          "class '" + c.name + "': regressed motion must be 12 x >=2, got " +
          std::to_string(c.regressed_q.rows()) + " x " + std::to_string(c.regressed_q.cols()));
    }
    if (!c.swept_volume || !(c.swept_volume->grid() == grid_)) {
      throw std::invalid_argument("class '" + c.name +
                                  "': swept volume is not on the model's grid");
    }
  }
}

}  // namespace foresight::model
