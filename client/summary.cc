#include "client/summary.h"

#include <cstdarg>
#include <cstdio>
#include <string>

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
      << " Gaussians per class over [time, 12 DoF]" << (info.synthetic ? " (trained on SYNTHETIC data)" : "")
      << "\n";
  out << "library: " << info.library_path << "\n";
  out << "created: " << info.created_utc << Format(", training took %.3f s", info.training_seconds)
      << ", seed " << info.seed << "\n";
  out << Format("time feature: sample index 0..%d x %.6g; covariance floor %.3g\n",
                info.samples_per_trajectory - 1, info.time_scale, info.covariance_floor);
  const Eigen::Vector3d hi = g.max_corner();
  out << Format("grid: %d x %d x %d voxels of %.3f m over [%.2f, %.2f] x [%.2f, %.2f] x [%.2f, %.2f] m; "
                "surface step %.3f m\n",
                g.dims.x(), g.dims.y(), g.dims.z(), g.voxel_size, g.origin.x(), hi.x(), g.origin.y(),
                hi.y(), g.origin.z(), hi.z(), info.surface_step);
  out << Format("%-10s %6s %7s %10s %6s %9s %12s %10s\n", "class", "used", "skipped", "components",
                "iters", "converged", "mean LL", "voxels");
  for (const model::ClassModel& c : model.classes()) {
    const model::ClassTrainingStats& s = c.stats;
    out << Format("%-10s %6d %7d %10d %6d %9s %12.4f %10zu\n", c.name.c_str(), s.trajectories_used,
                  s.trajectories_skipped, c.gmm->components(), s.em_iterations,
                  s.converged ? "yes" : "no", s.mean_log_likelihood, c.swept_volume->indices().size());
  }
}

}  // namespace foresight::client
