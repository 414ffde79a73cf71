#include "server/convert.h"

#include <google/protobuf/util/time_util.h>

#include <cmath>
#include <string>

#include "core/model/bundle.h"
#include "core/model/classifier_config.h"
#include "core/motion/trajectory.h"

namespace foresight::server {

void ToProto(const occupancy::GridSpec& grid, v1::GridSpec* out) {
  out->mutable_origin()->set_x(grid.origin.x());
  out->mutable_origin()->set_y(grid.origin.y());
  out->mutable_origin()->set_z(grid.origin.z());
  out->set_nx(grid.dims.x());
  out->set_ny(grid.dims.y());
  out->set_nz(grid.dims.z());
  out->set_voxel_size(grid.voxel_size);
}

std::optional<occupancy::GridSpec> FromProto(const v1::GridSpec& grid, const std::string& field,
                                             FieldViolations* violations) {
  const size_t before = violations->size();
  if (!grid.has_origin()) {
    violations->Add(field + ".origin", "required");
  } else if (!std::isfinite(grid.origin().x()) || !std::isfinite(grid.origin().y()) ||
             !std::isfinite(grid.origin().z())) {
    violations->Add(field + ".origin", "must be finite");
  }
  const int dims[3] = {grid.nx(), grid.ny(), grid.nz()};
  const char* names[3] = {".nx", ".ny", ".nz"};
  for (int a = 0; a < 3; ++a) {
    if (dims[a] <= 0) {
      violations->Add(field + names[a], "must be > 0, got " + std::to_string(dims[a]));
    }
  }
  if (!(std::isfinite(grid.voxel_size()) && grid.voxel_size() > 0.0)) {
    violations->Add(field + ".voxel_size",
                    "must be finite and > 0 m, got " + std::to_string(grid.voxel_size()));
  }
  if (violations->size() != before) return std::nullopt;
  occupancy::GridSpec out;
  out.origin = Eigen::Vector3d(grid.origin().x(), grid.origin().y(), grid.origin().z());
  out.dims = Eigen::Vector3i(grid.nx(), grid.ny(), grid.nz());
  out.voxel_size = grid.voxel_size();
  try {
    out.Validate();
  } catch (const std::invalid_argument& e) {
    violations->Add(field, e.what());
    return std::nullopt;
  }
  return out;
}

void ToProto(const StoredModel& stored, v1::Model* out) {
  const model::MotionModel& m = *stored.model;
  out->set_model_id(stored.id);
  for (const model::ClassModel& c : m.classes()) {
    v1::ModelClass* pc = out->add_classes();
    pc->set_name(c.name);
    pc->set_components(c.gmm ? c.gmm->components() : 0);
    pc->set_regression_samples(static_cast<int32_t>(c.regressed_q.cols()));
    pc->set_swept_voxels(c.swept_volume ? c.swept_volume->size() : 0);
    pc->set_swept_volume(c.swept_volume ? c.swept_volume->volume() : 0.0);
    v1::ClassTrainingStats* s = pc->mutable_stats();
    s->set_trajectories_used(c.stats.trajectories_used);
    s->set_trajectories_skipped(c.stats.trajectories_skipped);
    s->set_samples(c.stats.samples);
    s->set_unique_samples(c.stats.unique_samples);
    s->set_em_iterations(c.stats.em_iterations);
    s->set_converged(c.stats.converged);
    s->set_mean_log_likelihood(c.stats.mean_log_likelihood);
    s->set_fit_time(c.stats.fit_seconds);
  }
  for (const std::string_view name : motion::HumanDofNames()) out->add_dof_names(std::string(name));
  ToProto(m.grid(), out->mutable_grid());
  const model::ModelInfo& info = m.info();
  v1::TrainingSummary* t = out->mutable_training();
  t->set_library(info.library_path);
  t->set_synthetic(info.synthetic);
  t->set_seed(info.seed);
  t->set_components(info.components);
  t->set_covariance_floor(info.covariance_floor);
  t->set_samples_per_trajectory(info.samples_per_trajectory);
  t->set_time_scale(info.time_scale);
  t->set_surface_step(info.surface_step);
  t->set_training_time(info.training_seconds);
  google::protobuf::Timestamp created;
  // An unparsable creation time (never written by Foresight) stays unset.
  if (google::protobuf::util::TimeUtil::FromString(info.created_utc, &created)) {
    *out->mutable_create_time() = created;
  }
  out->set_bundle_size(stored.bundle_size);
  out->set_bundle_format_version(model::kBundleFormatVersion);
  v1::ClassifierSummary* k = out->mutable_classifier();
  const model::ClassifierConfig& config = info.classifier;
  k->set_calibrated(info.calibration.calibrated);
  for (const int d : config.relative_dofs) {
    k->add_relative_dofs(std::string(motion::HumanDofNames()[static_cast<size_t>(d)]));
  }
  if (config.relative_dofs.empty()) {
    k->set_features(v1::CLASSIFIER_FEATURES_ABSOLUTE);
  } else if (config.relative_dofs == model::DefaultRelativeDofs()) {
    k->set_features(v1::CLASSIFIER_FEATURES_PELVIS_RELATIVE);
  }
  k->set_hand_weight(config.hand_weight);
  k->set_hand_components(config.hand_weight > 0.0 ? config.hand_components : 0);
}

}  // namespace foresight::server
