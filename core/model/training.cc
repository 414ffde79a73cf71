#include "core/model/training.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <exception>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "core/common/cancel.h"
#include "core/common/clock.h"
#include "core/common/parallel_for.h"
#include "core/model/recognizer.h"
#include "core/prediction/classifier.h"
#include "core/prediction/gmr.h"

namespace foresight::model {
namespace {

using Clock = common::SteadyClock;
using common::SecondsSince;

void ValidateParams(const TrainingParams& p) {
  if (p.samples_per_trajectory < 2) {
    throw std::invalid_argument("samples_per_trajectory must be >= 2, got " +
                                std::to_string(p.samples_per_trajectory));
  }
  if (p.regression_samples < 2) {
    throw std::invalid_argument("regression_samples must be >= 2, got " +
                                std::to_string(p.regression_samples));
  }
  if (!(p.time_scale >= 0.0) || !std::isfinite(p.time_scale)) {
    throw std::invalid_argument("time_scale must be >= 0 (0 = automatic), got " +
                                std::to_string(p.time_scale));
  }
  if (p.threads < 0)
    throw std::invalid_argument("threads must be >= 0, got " + std::to_string(p.threads));
  ValidateClassifierConfig(p.classifier);
  p.grid.Validate();
}

// Fits one class: GMM over [time feature; q], GMR of q from time, swept volume of that motion.
// `classifier` is params.classifier resolved (MeasureClassifier).
ClassModel TrainClass(const motion::MotionClass& c, int skipped, const TrainingParams& params,
                      const ClassifierConfig& classifier, double time_scale,
                      const motion::HumanModel& human) {
  ClassModel out;
  out.name = c.name;
  const int spt = params.samples_per_trajectory;
  const Eigen::MatrixXd data = ClassTrainingData(c, spt, time_scale);
  const prediction::UniqueColumns unique = prediction::DeduplicateColumns(data);
  if (unique.data.cols() < params.gmm.components) {
    throw std::invalid_argument("class '" + c.name + "' has " + std::to_string(unique.data.cols()) +
                                " distinct postures, fewer than the " +
                                std::to_string(params.gmm.components) + " components asked for");
  }

  const Clock::time_point start = Clock::now();
  ThrowIfCancelled(params.cancel, "training");
  prediction::GmmFitResult fit = prediction::FitGmm(unique.data, unique.counts, params.gmm);
  out.stats.fit_seconds = SecondsSince(start);
  out.stats.trajectories_used = static_cast<int>(c.trajectories.size());
  out.stats.trajectories_skipped = skipped;
  out.stats.samples = static_cast<int>(data.cols());
  out.stats.unique_samples = static_cast<int>(unique.data.cols());
  out.stats.em_iterations = fit.iterations;
  out.stats.converged = fit.status == prediction::GmmFitStatus::kConverged;
  // The density of the scaled time feature is 1/time_scale that of the sample index.
  out.stats.mean_log_likelihood = fit.mean_log_likelihood + std::log(time_scale);
  out.gmm = std::make_shared<const prediction::Gmm>(std::move(fit.gmm));

  Eigen::MatrixXd inputs(1, params.regression_samples);
  for (int i = 0; i < params.regression_samples; ++i) {
    inputs(0, i) =
        time_scale * (spt - 1) * static_cast<double>(i) / (params.regression_samples - 1);
  }
  out.regressed_q = prediction::Gmr(*out.gmm, {0}).PredictMean(inputs);

  ThrowIfCancelled(params.cancel, "training");
  out.swept_volume = std::make_shared<const occupancy::SweptVolume>(
      occupancy::ComputeSweptVolume(human, out.regressed_q, params.grid, params.swept));

  ThrowIfCancelled(params.cancel, "training");
  const prediction::UniqueColumns features = prediction::DeduplicateColumns(
      ClassTrainingData(c, spt, classifier.time_scale, classifier.relative_dofs));
  out.classifier_gmm = std::make_shared<const prediction::Gmm>(
      prediction::FitGmm(features.data, features.counts,
                         ClassifierFitParams(params.gmm, classifier))
          .gmm);
  if (classifier.hand_weight > 0.0) {
    const prediction::UniqueColumns hand =
        prediction::DeduplicateColumns(HandTrainingData(c, spt, classifier.time_scale));
    out.hand_gmm = std::make_shared<const prediction::Gmm>(
        prediction::FitGmm(hand.data, hand.counts, HandFitParams(params.gmm, classifier)).gmm);
  }
  return out;
}

// Calls fn with every trajectory of the class as training sees it: resampled to spt samples,
// unless it is untimed with spt samples already.
template <typename Fn>
void ForEachTrainingTrajectory(const motion::MotionClass& motion_class, int spt, const Fn& fn) {
  for (const motion::Trajectory& t : motion_class.trajectories) {
    if (!t.timed && t.size() == spt) {
      fn(t);
    } else {
      fn(motion::ResampleUniform(t, spt));
    }
  }
}

// Corrupt trajectories the loader skipped, per class (files are named compound_<k>.csv).
std::vector<int> SkippedPerClass(const motion::MotionLibrary& library) {
  std::vector<int> skipped(library.classes.size(), 0);
  for (const motion::SkippedTrajectory& s : library.skipped) {
    for (size_t k = 0; k < library.classes.size(); ++k) {
      const std::string suffix = "compound_" + std::to_string(k) + ".csv";
      if (s.file.size() >= suffix.size() &&
          s.file.compare(s.file.size() - suffix.size(), suffix.size(), suffix) == 0) {
        ++skipped[k];
      }
    }
  }
  return skipped;
}

// Fits every class on `threads` workers (TrainClass), reporting each finished one; once a class
// fails no other starts, and the first error is rethrown.
std::vector<ClassModel> FitClasses(const motion::MotionLibrary& library,
                                   const TrainingParams& resolved, double time_scale,
                                   const motion::HumanModel& human, int threads,
                                   const TrainingProgress& progress) {
  const std::vector<int> skipped = SkippedPerClass(library);
  const int total = static_cast<int>(library.classes.size());
  std::vector<ClassModel> classes(library.classes.size());
  std::mutex progress_mutex;
  int done = 0;
  common::ParallelFor(total, threads, nullptr, [&](int k) {
    const auto c = static_cast<size_t>(k);
    ThrowIfCancelled(resolved.cancel, "training");
    classes[c] = TrainClass(library.classes[c], skipped[c], resolved, resolved.classifier,
                            time_scale, human);
    if (progress) {
      const std::lock_guard<std::mutex> lock(progress_mutex);
      progress(++done, total, library.classes[c].name);
    }
  });
  return classes;
}

}  // namespace

Eigen::MatrixXd ClassTrainingData(const motion::MotionClass& motion_class,
                                  int samples_per_trajectory, double time_scale,
                                  const std::vector<int>& relative_dofs) {
  const int spt = samples_per_trajectory;
  Eigen::MatrixXd data(1 + motion::kHumanDof,
                       spt * static_cast<Eigen::Index>(motion_class.trajectories.size()));
  Eigen::Index col = 0;
  ForEachTrainingTrajectory(motion_class, spt, [&](const motion::Trajectory& r) {
    for (int i = 0; i < spt; ++i, ++col) {
      data(0, col) = time_scale * i;
      data.block(1, col, motion::kHumanDof, 1) = r.q.col(i);
      for (const int d : relative_dofs) data(1 + d, col) -= r.q(d, 0);
    }
  });
  return data;
}

Eigen::MatrixXd HandTrainingData(const motion::MotionClass& motion_class,
                                 int samples_per_trajectory, double time_scale) {
  const int spt = samples_per_trajectory;
  Eigen::MatrixXd data(4, spt * static_cast<Eigen::Index>(motion_class.trajectories.size()));
  Eigen::Index col = 0;
  ForEachTrainingTrajectory(motion_class, spt, [&](const motion::Trajectory& r) {
    for (int i = 0; i < spt; ++i, ++col) {
      data(0, col) = time_scale * i;
      data.block<3, 1>(1, col) = prediction::HandDisplacementFeature(r.q.col(i), r.q.col(0));
    }
  });
  return data;
}

occupancy::GridSpec AutomaticGrid(const motion::MotionLibrary& library,
                                  const motion::HumanModel& human, double voxel_size,
                                  double margin) {
  if (!(voxel_size > 0.0) || !(margin >= 0.0)) {
    throw std::invalid_argument("AutomaticGrid: voxel size must be > 0 and margin >= 0");
  }
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (const motion::MotionClass& c : library.classes) {
    for (const motion::Trajectory& t : c.trajectories) {
      // Every 5th posture and the last: consecutive postures move the body by centimetres.
      auto extend = [&](int col) {
        const Eigen::Matrix3Xd p = human.SurfacePoints(t.q.col(col), 0.05);
        lo = lo.cwiseMin(p.rowwise().minCoeff());
        hi = hi.cwiseMax(p.rowwise().maxCoeff());
      };
      for (int i = 0; i < t.size(); i += 5) extend(i);
      if (t.size() > 0) extend(t.size() - 1);
    }
  }
  if (!lo.allFinite()) throw std::invalid_argument("AutomaticGrid: library holds no posture");
  occupancy::GridSpec g;
  g.voxel_size = voxel_size;
  for (int a = 0; a < 3; ++a) {
    const double l = std::floor((lo(a) - margin) / voxel_size) * voxel_size;
    const double h = std::ceil((hi(a) + margin) / voxel_size) * voxel_size;
    g.origin(a) = l;
    g.dims(a) = std::max(1, static_cast<int>(std::lround((h - l) / voxel_size)));
  }
  g.Validate();
  return g;
}

ClassifierConfig MeasureClassifier(const motion::MotionLibrary& library, int samples_per_trajectory,
                                   const ClassifierConfig& config) {
  const int spt = samples_per_trajectory;
  double seconds = 0.0, distinct = 0.0, reach = 0.0;
  int count = 0;
  for (const motion::MotionClass& c : library.classes) {
    for (const motion::Trajectory& t : c.trajectories) {
      seconds += t.timed ? t.duration() : (t.size() - 1) * config.frame_period;
      const bool as_is = !t.timed && t.size() == spt;
      const motion::Trajectory r = as_is ? t : motion::ResampleUniform(t, spt);
      int n = r.size() > 0 ? 1 : 0;
      double far = 0.0;
      for (int i = 1; i < r.size(); ++i) {
        n += (r.q.col(i) == r.q.col(i - 1)) ? 0 : 1;
        far = std::max(far, (r.q.col(i) - r.q.col(0)).norm());
      }
      reach += far;
      distinct += n;
      ++count;
    }
  }
  if (count == 0) throw std::invalid_argument("the library holds no trajectories");
  if (!(seconds > 0.0)) throw std::invalid_argument("the library's motions have zero duration");
  ClassifierConfig out = config;
  const double nominal_postures = distinct / count;
  if (!(out.time_scale > 0.0)) out.time_scale = AutomaticTimeScale(library, spt);
  if (!(out.chain.nominal_postures > 0.0)) out.chain.nominal_postures = nominal_postures;
  if (!(out.speed.index_rate > 0.0)) out.speed.index_rate = (spt - 1) / (seconds / count);
  // Reach per posture such that a mean motion ends at progress = its mean distinct postures.
  if (!(out.progress_step > 0.0)) {
    out.progress_step = nominal_postures > 1.0 ? reach / count / (nominal_postures - 1.0) : 0.0;
  }
  return out;
}

double AutomaticTimeScale(const motion::MotionLibrary& library, int samples_per_trajectory) {
  // Pooled per-DoF standard deviation over all postures, averaged over the DoFs, against the
  // standard deviation of a uniform sample index 0..S-1.
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(motion::kHumanDof);
  Eigen::VectorXd sum_sq = Eigen::VectorXd::Zero(motion::kHumanDof);
  double n = 0.0;
  for (const motion::MotionClass& c : library.classes) {
    for (const motion::Trajectory& t : c.trajectories) {
      sum += t.q.rowwise().sum();
      sum_sq += t.q.array().square().rowwise().sum().matrix();
      n += t.size();
    }
  }
  if (n < 2) throw std::invalid_argument("library holds fewer than 2 postures");
  const Eigen::VectorXd mean = sum / n;
  const Eigen::VectorXd var = (sum_sq / n - mean.array().square().matrix()).cwiseMax(0.0);
  const double mean_std = var.cwiseSqrt().mean();
  const double s = samples_per_trajectory;
  const double index_std = std::sqrt((s * s - 1.0) / 12.0);
  if (!(mean_std > 0.0)) return 1.0 / index_std;
  return mean_std / index_std;
}

double EstimateTrainingBytes(const std::vector<int64_t>& trajectories_per_class,
                             const TrainingParams& params) {
  // Doubles per training column at the peak of a class: about 75 for the data and its copies
  // (the resampled data, the deduplicated copy, FitGmm's prepared copy, the E-step's gathered and
  // transposed blocks) plus two per component (responsibilities and k-means distances); 100 and
  // a quarter more for the allocator and the smaller buffers.
  const int k = std::max(params.gmm.components, params.classifier.hand_components);
  const double per_column = 1.25 * sizeof(double) * (100.0 + 2.0 * k);
  std::vector<double> columns;
  columns.reserve(trajectories_per_class.size());
  for (const int64_t t : trajectories_per_class) {
    columns.push_back(static_cast<double>(t) * params.samples_per_trajectory);
  }
  std::sort(columns.rbegin(), columns.rend());
  const int hw = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const size_t threads = static_cast<size_t>(params.threads > 0 ? params.threads : hw);
  double concurrent = 0.0;
  for (size_t i = 0; i < columns.size() && i < threads; ++i) concurrent += columns[i];
  return per_column * concurrent;
}

std::shared_ptr<const MotionModel> TrainMotionModel(const motion::MotionLibrary& library,
                                                    const TrainingParams& params,
                                                    const TrainingProgress& progress) {
  ValidateParams(params);
  if (library.classes.size() < 2) {
    throw std::invalid_argument("training needs at least 2 classes, library has " +
                                std::to_string(library.classes.size()));
  }
  const Clock::time_point start = Clock::now();
  const int spt = params.samples_per_trajectory;
  const double time_scale =
      params.time_scale > 0.0 ? params.time_scale : AutomaticTimeScale(library, spt);
  const motion::HumanModel human(params.human);
  TrainingParams resolved = params;
  if (params.cancel != nullptr) resolved.gmm.cancel = params.cancel;
  if (params.auto_grid) {
    resolved.grid = AutomaticGrid(library, human, params.grid.voxel_size, params.auto_grid_margin);
  }
  // Before any class is fitted: a grid the model may not have would waste the whole run.
  CheckModelGrid(resolved.grid);
  resolved.classifier = MeasureClassifier(library, spt, params.classifier);
  const int threads = params.threads > 0
                          ? params.threads
                          : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::vector<ClassModel> classes =
      FitClasses(library, resolved, time_scale, human, threads, progress);

  ModelInfo info;
  info.library_path = library.path;
  info.synthetic = library.synthetic;
  info.seed = params.gmm.seed;
  info.components = params.gmm.components;
  info.covariance_floor = params.gmm.covariance_floor;
  info.samples_per_trajectory = spt;
  info.time_scale = time_scale;
  info.surface_step = params.swept.surface_step;
  info.created_utc = common::UtcNowIso8601();
  info.classifier = resolved.classifier;
  info.training_seconds = SecondsSince(start);
  auto model = std::make_shared<const MotionModel>(info, params.human, resolved.grid, classes);
  if (!params.classifier.calibrate) return model;
  ThrowIfCancelled(params.cancel, "training");
  info.calibration = CalibrateClassifier(*model, library, threads);
  info.training_seconds = SecondsSince(start);
  return std::make_shared<const MotionModel>(std::move(info), params.human, resolved.grid,
                                             std::move(classes));
}

}  // namespace foresight::model
