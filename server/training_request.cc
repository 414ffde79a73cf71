#include "server/training_request.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <string>

#include "core/common/demand.h"
#include "core/model/classifier_config.h"
#include "core/motion/library.h"
#include "core/motion/trajectory.h"
#include "server/convert.h"
#include "server/errors.h"
#include "server/model_store.h"

namespace foresight::server {
namespace {

constexpr size_t kMaxNameBytes = 256;
constexpr double kMiB = 1024.0 * 1024.0;

// What a received library holds per posture: the 12 DoF and the time, doubles, and the
// trajectory's bookkeeping spread over its postures.
double LibraryBytes(int64_t postures) {
  return static_cast<double>(postures) * (motion::kHumanDof + 1) * sizeof(double) * 1.25;
}
constexpr size_t kMaxLabelBytes = 1024;
constexpr int kMaxClasses = 1000;

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%g", v);
  return buf;
}

// A zero count means `fallback`; otherwise it must lie in [lo, hi].
int CountOrDefault(int value, int fallback, int lo, int hi, const std::string& field,
                   FieldViolations* violations) {
  if (value == 0) return fallback;
  if (value < lo || value > hi) {
    violations->Add(field, "must be in " + std::to_string(lo) + ".." + std::to_string(hi) +
                               " (0 = " + std::to_string(fallback) + "), got " +
                               std::to_string(value));
  }
  return value;
}

// A zero length means `fallback`; otherwise it must be finite and lie in [lo, hi].
double LengthOrDefault(double value, double fallback, double lo, double hi,
                       const std::string& field, FieldViolations* violations) {
  if (value == 0.0) return fallback;
  if (!(std::isfinite(value) && value >= lo && value <= hi)) {
    violations->Add(field, "must be in [" + Num(lo) + ", " + Num(hi) + "] (0 = " + Num(fallback) +
                               "), got " + Num(value));
  }
  return value;
}

}  // namespace

grpc::Status TrainingRequest::Start(const v1::TrainModelStart& start) {
  FORESIGHT_DEMAND(!started_);
  FieldViolations violations;
  if (!start.model_id().empty() && !ModelStore::IsValidId(start.model_id())) {
    violations.Add("start.model_id", Quoted(start.model_id()) +
                                         " is not a valid id ([A-Za-z0-9][A-Za-z0-9._-]{0,63})");
  }
  if (start.class_names_size() < 2 || start.class_names_size() > kMaxClasses) {
    violations.Add("start.class_names", "needs 2.." + std::to_string(kMaxClasses) +
                                            " classes, got " +
                                            std::to_string(start.class_names_size()));
  }
  std::set<std::string> seen;
  for (int k = 0; k < start.class_names_size(); ++k) {
    const std::string& name = start.class_names(k);
    const std::string field = "start.class_names[" + std::to_string(k) + "]";
    if (name.empty() || name.size() > kMaxNameBytes) {
      violations.Add(field, "must be 1.." + std::to_string(kMaxNameBytes) + " bytes");
    } else if (!seen.insert(name).second) {
      violations.Add(field, "repeats class name '" + name + "'");
    }
  }
  if (start.library_name().size() > kMaxLabelBytes) {
    violations.Add("start.library_name",
                   "must be at most " + std::to_string(kMaxLabelBytes) + " bytes");
  }

  const v1::TrainingOptions& o = start.options();
  const std::string opt = "start.options.";
  model::TrainingParams p;
  p.gmm.components = CountOrDefault(o.components(), 20, 1, 1000, opt + "components", &violations);
  p.gmm.seed = o.seed();
  if (o.covariance_floor() != 0.0) {
    if (!(std::isfinite(o.covariance_floor()) && o.covariance_floor() > 0.0)) {
      violations.Add(opt + "covariance_floor",
                     "must be finite and > 0 (0 = default), got " + Num(o.covariance_floor()));
    }
    p.gmm.covariance_floor = o.covariance_floor();
  }
  p.gmm.max_iterations = CountOrDefault(o.max_em_iterations(), p.gmm.max_iterations, 1, 100000,
                                        opt + "max_em_iterations", &violations);
  p.gmm.min_iterations = std::min(p.gmm.min_iterations, p.gmm.max_iterations);
  p.samples_per_trajectory = CountOrDefault(o.samples_per_trajectory(), 100, 2, 10000,
                                            opt + "samples_per_trajectory", &violations);
  if (!(std::isfinite(o.time_scale()) && o.time_scale() >= 0.0)) {
    violations.Add(opt + "time_scale",
                   "must be finite and >= 0 (0 = automatic), got " + Num(o.time_scale()));
  }
  p.time_scale = o.time_scale();
  p.regression_samples = CountOrDefault(o.regression_samples(), 100, 2, 10000,
                                        opt + "regression_samples", &violations);
  if (o.has_grid()) {
    const std::optional<occupancy::GridSpec> grid = FromProto(o.grid(), opt + "grid", &violations);
    if (grid) p.grid = *grid;
    p.auto_grid = false;
  } else {
    p.auto_grid = true;
    p.grid.voxel_size =
        LengthOrDefault(o.voxel_size(), 0.05, 0.005, 1.0, opt + "voxel_size", &violations);
    if (o.has_grid_margin()) {
      if (!(std::isfinite(o.grid_margin()) && o.grid_margin() >= 0.0 && o.grid_margin() <= 10.0)) {
        violations.Add(opt + "grid_margin", "must be in [0, 10] m, got " + Num(o.grid_margin()));
      }
      p.auto_grid_margin = o.grid_margin();
    }
  }
  p.swept.surface_step =
      LengthOrDefault(o.surface_step(), 0.02, 0.002, 0.5, opt + "surface_step", &violations);
  model::ClassifierConfig& c = p.classifier;
  if (o.has_calibrate()) c.calibrate = o.calibrate();
  if (o.has_hand_weight()) {
    if (!(std::isfinite(o.hand_weight()) && o.hand_weight() >= 0.0 && o.hand_weight() <= 100.0)) {
      violations.Add(opt + "hand_weight",
                     "must be in [0, 100] (0 = no hand expert), got " + Num(o.hand_weight()));
    }
    c.hand_weight = o.hand_weight();
  }
  c.hand_components = CountOrDefault(o.hand_components(), c.hand_components, 1, 1000,
                                     opt + "hand_components", &violations);
  switch (o.features()) {
    case v1::CLASSIFIER_FEATURES_UNSPECIFIED:
    case v1::CLASSIFIER_FEATURES_PELVIS_RELATIVE:
      c.relative_dofs = model::DefaultRelativeDofs();
      break;
    case v1::CLASSIFIER_FEATURES_ABSOLUTE:
      c.relative_dofs.clear();
      break;
    default:
      violations.Add(opt + "features", "unknown value " + std::to_string(o.features()));
  }
  p.threads = limits_.threads;
  if (!violations.empty()) return violations.ToStatus();

  started_ = true;
  model_id_ = start.model_id();
  params_ = p;
  library_ = motion::MotionLibrary{};
  for (const std::string& name : start.class_names()) library_.classes.push_back({name, {}});
  per_class_.assign(library_.classes.size(), 0);
  library_.synthetic = start.synthetic();
  library_.path = start.library_name().empty() ? "TrainModel RPC" : start.library_name();
  return grpc::Status::OK;
}

grpc::Status TrainingRequest::Add(const v1::TrainingTrajectory& t) {
  FORESIGHT_DEMAND(started_);
  const int index = trajectories_;
  FieldViolations violations;
  const int classes = static_cast<int>(library_.classes.size());
  if (t.class_index() < 0 || t.class_index() >= classes) {
    violations.Add("trajectory.class_index", "must be in 0.." + std::to_string(classes - 1) +
                                                 " (start.class_names), got " +
                                                 std::to_string(t.class_index()));
  }
  const int size = t.positions_size();
  if (size % motion::kHumanDof != 0 || size < 2 * motion::kHumanDof) {
    violations.Add("trajectory.positions", "size must be 12 DoF x N postures with N >= 2, got " +
                                               std::to_string(size) + " values");
    return violations.ToStatus();
  }
  const int n = size / motion::kHumanDof;
  for (int i = 0; i < size; ++i) {
    if (!std::isfinite(t.positions(i))) {
      violations.Add("trajectory.positions[" + std::to_string(i) + "]",
                     "not finite (posture " + std::to_string(i / motion::kHumanDof) + ", DoF " +
                         std::string(motion::HumanDofNames()[i % motion::kHumanDof]) + ")");
      break;  // one is enough to reject the message
    }
  }
  if (violations.empty()) {
    const std::string implausible = motion::ImplausibleReason(
        Eigen::Map<const Eigen::MatrixXd>(t.positions().data(), motion::kHumanDof, n));
    if (!implausible.empty()) violations.Add("trajectory.positions", implausible);
  }
  if (t.times_size() != 0) {
    if (t.times_size() != n) {
      violations.Add("trajectory.times", "must be empty or hold one time per posture (" +
                                             std::to_string(n) + "), got " +
                                             std::to_string(t.times_size()));
    } else {
      for (int i = 0; i < n; ++i) {
        if (!(std::abs(t.times(i)) <= motion::kMaxLibraryTime)) {
          violations.Add("trajectory.times[" + std::to_string(i) + "]",
                         "must be finite and within +-" + Num(motion::kMaxLibraryTime) +
                             " s, got " + Num(t.times(i)));
          break;
        }
        if (i > 0 && t.times(i) < t.times(i - 1)) {
          violations.Add(
              "trajectory.times[" + std::to_string(i) + "]",
              "goes back in time: " + Num(t.times(i)) + " s after " + Num(t.times(i - 1)) + " s");
          break;
        }
      }
    }
  }
  if (t.source().size() > kMaxLabelBytes) {
    violations.Add("trajectory.source",
                   "must be at most " + std::to_string(kMaxLabelBytes) + " bytes");
  }
  if (!violations.empty()) return violations.ToStatus();
  if (trajectories_ + 1 > limits_.max_trajectories || postures_ + n > limits_.max_postures) {
    return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                        "library too large: the server takes at most " +
                            std::to_string(limits_.max_trajectories) + " trajectories and " +
                            std::to_string(limits_.max_postures) + " postures per TrainModel call");
  }
  {
    // Refused as soon as it is known, not after the whole library was received.
    std::vector<int64_t> counts = per_class_;
    ++counts[static_cast<size_t>(t.class_index())];
    const double needed =
        LibraryBytes(postures_ + n) + model::EstimateTrainingBytes(counts, params_);
    if (needed > limits_.max_memory_bytes) {
      return ErrorWithReason(
          grpc::StatusCode::RESOURCE_EXHAUSTED,
          "library too large to train: " + std::to_string(trajectories_ + 1) + " trajectories at " +
              std::to_string(params_.samples_per_trajectory) + " samples each with " +
              std::to_string(params_.gmm.components) + " components need about " +
              std::to_string(static_cast<int64_t>(needed / kMiB)) +
              " MiB, more than this server's " +
              std::to_string(static_cast<int64_t>(limits_.max_memory_bytes / kMiB)) +
              " MiB per training (--max-training-memory); send fewer trajectories or lower "
              "start.options.samples_per_trajectory or components",
          "TRAINING_MEMORY_CAP");
    }
  }

  motion::Trajectory traj;
  traj.q = Eigen::Map<const Eigen::MatrixXd>(t.positions().data(), motion::kHumanDof, n);
  motion::UnwrapAngles(&traj.q);
  if (t.times_size() != 0) {
    traj.time = Eigen::Map<const Eigen::VectorXd>(t.times().data(), n);
    traj.timed = true;
  } else {
    traj.time = Eigen::VectorXd::LinSpaced(n, 0.0, n - 1.0);
    traj.timed = false;
  }
  traj.source = t.source().empty() ? "trajectory " + std::to_string(index) : t.source();
  library_.classes[static_cast<size_t>(t.class_index())].trajectories.push_back(std::move(traj));
  ++per_class_[static_cast<size_t>(t.class_index())];
  ++trajectories_;
  postures_ += n;
  return grpc::Status::OK;
}

double TrainingRequest::memory_bytes() const {
  return LibraryBytes(postures_) + model::EstimateTrainingBytes(per_class_, params_);
}

grpc::Status TrainingRequest::Complete() const {
  FORESIGHT_DEMAND(started_);
  FieldViolations violations;
  for (size_t k = 0; k < library_.classes.size(); ++k) {
    const size_t received = library_.classes[k].trajectories.size();
    if (received == 0) {
      violations.Add("start.class_names[" + std::to_string(k) + "]",
                     "class '" + library_.classes[k].name + "' received no trajectory");
    } else if (received < 2 && params_.classifier.calibrate) {
      violations.Add("start.class_names[" + std::to_string(k) + "]",
                     "class '" + library_.classes[k].name +
                         "' received 1 trajectory; calibrating the classifier holds each one "
                         "out in turn and needs at least 2 per class");
    }
  }
  return violations.empty() ? grpc::Status::OK : violations.ToStatus();
}

}  // namespace foresight::server
