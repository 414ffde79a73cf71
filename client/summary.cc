#include "client/summary.h"

#include <cstdarg>
#include <cstdio>
#include <iomanip>
#include <sstream>
#include <string>

#include "core/motion/trajectory.h"

namespace foresight::client {
namespace {

std::string Format(const char* fmt, ...) __attribute__((format(printf, 1, 2)));
std::string Format(const char* fmt, ...) {
  char buf[512];
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(buf, sizeof(buf), fmt, args);
  va_end(args);
  return buf;
}

}  // namespace

void PrintModelSummary(const model::MotionModel& model, std::ostream& out) {
  const model::ModelInfo& info = model.info();
  const occupancy::GridSpec& g = model.grid();
  out << "model: " << model.num_classes() << " classes, " << info.components
      << " Gaussians per class over [time, 12 DoF]"
      << (info.synthetic ? " (trained on SYNTHETIC data)" : "") << "\n";
  out << "library: " << info.library_path << "\n";
  out << "created: " << info.created_utc << Format(", training took %.3f s", info.training_seconds)
      << ", seed " << info.seed << "\n";
  out << Format("time feature: sample index 0..%d x %.6g; covariance floor %.3g\n",
                info.samples_per_trajectory - 1, info.time_scale, info.covariance_floor);
  const Eigen::Vector3d hi = g.max_corner();
  out << Format(
      "grid: %d x %d x %d voxels of %.3f m over [%.2f, %.2f] x [%.2f, %.2f] x [%.2f, %.2f] m; "
      "surface step %.3f m\n",
      g.dims.x(), g.dims.y(), g.dims.z(), g.voxel_size, g.origin.x(), hi.x(), g.origin.y(), hi.y(),
      g.origin.z(), hi.z(), info.surface_step);
  {
    const model::ClassifierConfig& c = info.classifier;
    const model::ClassModel& first = model.classes().front();
    out << "classifier: " << first.classifier_gmm->components()
        << " Gaussians per class over [phase, joint angles]"
        << (c.relative_dofs.empty()
                ? std::string(" (absolute postures)")
                : " (" + motion::JoinDofNames(c.relative_dofs) + " relative to the first posture)");
    if (c.hand_weight > 0.0 && first.hand_gmm) {
      out << Format(" and %d over [phase, hand displacement] at weight %.3g",
                    first.hand_gmm->components(), c.hand_weight);
    }
    out << Format("; %d speed hypotheses over %.3g..%.3gx; outlier weight %.3g\n",
                  c.speed.hypotheses, c.speed.min_speed, c.speed.max_speed, c.outlier_weight);
    if (info.calibration.calibrated) {
      PrintCalibration(info.calibration, out);
    } else {
      out << "calibration: none (the posterior is the softmax of the raw scores)\n";
    }
  }
  out << Format("%-10s %6s %7s %10s %6s %9s %12s %10s\n", "class", "used", "skipped", "components",
                "iters", "converged", "mean LL", "voxels");
  for (const model::ClassModel& c : model.classes()) {
    const model::ClassTrainingStats& s = c.stats;
    out << Format("%-10s %6d %7d %10d %6d %9s %12.4f %10zu\n", c.name.c_str(), s.trajectories_used,
                  s.trajectories_skipped, c.gmm->components(), s.em_iterations,
                  s.converged ? "yes" : "no", s.mean_log_likelihood,
                  c.swept_volume->indices().size());
  }
}

void PrintCalibration(const prediction::Calibration& cal, std::ostream& out) {
  std::ostringstream line;
  line << std::fixed << "calibration: p = (1 - e(n)) softmax(scores * a(n)) + e(n) / C, n = "
       << (cal.key == prediction::CalibrationKey::kProgress ? "progress (reach)"
                                                            : "distinct postures")
       << ", a and e piecewise linear in log n through (n, a, e):";
  for (size_t j = 0; j < cal.knot_postures.size(); ++j) {
    line << " (" << std::setprecision(0) << cal.knot_postures[j] << ", " << std::setprecision(5)
         << cal.knot_scales[j] << ", " << std::setprecision(3)
         << (j < cal.knot_mixes.size() ? cal.knot_mixes[j] : cal.uniform_mix) << ")";
  }
  out << line.str() << "\n";
}

void PrintLibraryNotes(const motion::MotionLibrary& library, std::ostream& out) {
  for (const motion::SkippedTrajectory& s : library.skipped) {
    out << "skipped corrupt trajectory " << s.trajectory << " of " << s.file << " (line "
        << s.first_line << "): " << s.reason << "\n";
  }
  if (library.keypoint_fits.empty()) return;
  int frames = 0;
  int fitted = 0;
  double residual = 0.0;
  for (const motion::KeypointFileFit& f : library.keypoint_fits) {
    out << std::setprecision(4) << "keypoints " << f.file << " (" << f.joint_set << "): fitted "
        << f.fitted << " of " << f.frames << " frames, mean residual " << f.residual_mean
        << " m, body scale " << f.body_scale << "\n";
    frames += f.frames;
    fitted += f.fitted;
    residual += f.residual_mean * f.fitted;
  }
  out << "keypoint recordings: " << library.keypoint_fits.size() << " motions, fitted " << fitted
      << " of " << frames << " frames by inverse kinematics, mean residual "
      << (fitted > 0 ? residual / fitted : 0.0) << " m\n";
}

}  // namespace foresight::client
