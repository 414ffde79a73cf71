// `foresight train` and `foresight inspect`.
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "client/command.h"
#include "client/output.h"
#include "client/progress.h"
#include "client/summary.h"
#include "core/model/bundle.h"
#include "core/model/training.h"
#include "core/motion/library.h"
#include "core/occupancy/octomap_export.h"

namespace foresight::client {
namespace {

struct TrainOptions {
  std::string library;
  std::string out;
  int components = 20;
  uint64_t seed = 1;
  double covariance_floor = 0.0;  // 0 = the pipeline's default
  int threads = 0;
  bool strict = false;
  double voxel_size = 0.05;
  std::vector<double> grid_min;
  std::vector<int> grid_dims;
  double surface_step = 0.02;
  bool calibrate = true;
  bool absolute = false;
  double hand_weight = model::ClassifierConfig().hand_weight;
  int hand_components = model::ClassifierConfig().hand_components;
  motion::KeypointFitParams keypoint_fit;
};

int RunTrain(const TrainOptions& o) {
  PrepareOutputFile(o.out);  // a long training never ends in a failed write
  motion::LibraryLoadOptions load;
  load.refuse_corrupt = o.strict;
  load.keypoint_fit = o.keypoint_fit;
  const motion::MotionLibrary library = motion::LoadLibrary(o.library, load);
  PrintLibraryNotes(library, std::cerr);
  if (library.synthetic) std::cerr << "note: " << o.library << " is a SYNTHETIC library\n";

  model::TrainingParams params;
  params.gmm.components = o.components;
  params.gmm.seed = o.seed;
  if (o.covariance_floor > 0.0) params.gmm.covariance_floor = o.covariance_floor;
  params.threads = o.threads;
  params.grid.voxel_size = o.voxel_size;
  params.auto_grid = o.grid_min.empty() && o.grid_dims.empty();
  if (!params.auto_grid && (o.grid_min.empty() || o.grid_dims.empty())) {
    throw std::invalid_argument(
        "--grid-min and --grid-dims go together (neither: a grid fitted to the library)");
  }
  if (!o.grid_min.empty())
    params.grid.origin = Eigen::Vector3d(o.grid_min[0], o.grid_min[1], o.grid_min[2]);
  if (!o.grid_dims.empty())
    params.grid.dims = Eigen::Vector3i(o.grid_dims[0], o.grid_dims[1], o.grid_dims[2]);
  params.swept.surface_step = o.surface_step;
  params.classifier.hand_weight = o.hand_weight;
  params.classifier.hand_components = o.hand_components;
  if (o.absolute) params.classifier.relative_dofs.clear();
  params.classifier.calibrate = o.calibrate;

  ProgressBar bar("training " + std::to_string(library.classes.size()) + " classes");
  const std::shared_ptr<const model::MotionModel> out =
      model::TrainMotionModel(library, params, [&](int done, int total, const std::string& what) {
        bar.Update(done, total, what);
        if (done == total && o.calibrate) {
          bar.Finish();
          std::cerr << "calibrating the classifier by approximate leave-one-out\n";
        }
      });
  bar.Finish();
  if (o.calibrate) {
    std::cout << "classifier calibrated by approximate leave-one-out (fitted NLL "
              << out->info().calibration.fitted_nll << " nats)\n";
  }
  model::WriteBundleFile(*out, o.out);
  PrintModelSummary(*out, std::cout);
  std::cout << "wrote " << o.out << "\n";
  return kExitOk;
}

}  // namespace

CommandRunner RegisterTrain(CLI::App& app) {
  auto o = std::make_shared<TrainOptions>();
  CLI::App* cmd = app.add_subcommand(
      "train",
      "Fit one GMM per motion class over [time, 12 DoF] (EM), regress its representative motion "
      "(GMR), compute the voxels the body sweeps along it, fit the online classifier (a GMM per "
      "class on the pelvis translation relative to the first posture, its posterior calibrated "
      "by approximate leave-one-out) and write a model bundle.");
  cmd->add_option("--library", o->library,
                  "Motion library directory (compound or raw layout; raw motions may be "
                  "body-tracker keypoint recordings, fitted by inverse kinematics)")
      ->required()
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--out", o->out,
                  "Model bundle file to write (atomically; missing directories are created)")
      ->required();
  cmd->add_option("--components", o->components, "Gaussians per class")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  cmd->add_option("--seed", o->seed, "Seed of the k-means++ initialisation")->capture_default_str();
  cmd->add_option("--covariance-floor", o->covariance_floor,
                  "Added to every covariance diagonal, squared data units (default 1e-5)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--threads", o->threads, "Worker threads (0 = one per core)")
      ->capture_default_str()
      ->check(CLI::Range(0, 256));
  cmd->add_option("--keypoint-max-residual", o->keypoint_fit.max_residual_rms,
                  "Keypoint recordings in the library: a frame whose inverse-kinematics fit "
                  "leaves a larger RMS residual (m) is left out of its motion")
      ->capture_default_str()
      ->check(CLI::Range(0.001, 10.0));
  cmd->add_flag("--strict", o->strict,
                "Refuse a library holding corrupt trajectories instead of skipping them");
  cmd->add_option("--voxel-size", o->voxel_size, "Swept-volume voxel edge, m")
      ->capture_default_str()
      ->check(CLI::Range(0.005, 1.0));
  cmd->add_option("--grid-min", o->grid_min,
                  "Grid min corner x y z, m, in the library's frame (default: fitted to the "
                  "library's postures)")
      ->expected(3);
  cmd->add_option("--grid-dims", o->grid_dims, "Grid voxels along x y z (with --grid-min)")
      ->expected(3)
      ->check(CLI::Range(1, 4096));
  cmd->add_option("--surface-step", o->surface_step, "Human surface sampling step, m")
      ->capture_default_str()
      ->check(CLI::Range(0.002, 0.5));
  cmd->add_option("--hand-weight", o->hand_weight,
                  "Weight of the classifier's second expert per class, which scores the hand's "
                  "displacement since the motion's first posture (0 = posture GMM only)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 100.0));
  cmd->add_option("--hand-components", o->hand_components, "Gaussians per class of the hand expert")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  cmd->add_flag("--absolute", o->absolute,
                "Fit the classifier on absolute postures, as the paper does, instead of the "
                "pelvis translation relative to the motion's first posture. Where the person "
                "stands then counts as evidence: when each class was recorded from its own "
                "standing place, that recognises the library's motions earlier, and misleads "
                "once people stand elsewhere");
  cmd->add_flag("!--no-calibrate", o->calibrate,
                "Skip fitting the classifier's posterior calibration (approximate leave-one-out "
                "on the library); the bundle's posterior is then the uncalibrated softmax");
  return [o] { return RunTrain(*o); };
}

CommandRunner RegisterInspect(CLI::App& app) {
  auto path = std::make_shared<std::string>();
  auto octomap_dir = std::make_shared<std::string>();
  auto format = std::make_shared<std::string>("bt");
  CLI::App* cmd = app.add_subcommand(
      "inspect",
      "Print a model bundle's summary; exit 1 with the reason if it is not a valid bundle.");
  cmd->add_option("file", *path, "Model bundle file")->required();
  cmd->add_option("--octomap", *octomap_dir,
                  "Also write each class's swept volume as an OctoMap file DIR/<class>.<format> "
                  "(view with octovis)");
  cmd->add_option("--format", *format,
                  "OctoMap format: bt (binary occupancy) or ot (full probabilities)")
      ->capture_default_str()
      ->check(CLI::IsMember({"bt", "ot"}));
  return [path, octomap_dir, format] {
    const std::shared_ptr<const model::MotionModel> m = model::ReadBundleFile(*path);
    std::cout << *path << "\n";
    PrintModelSummary(*m, std::cout);
    if (!octomap_dir->empty()) {
      MakeOutputDirectory(*octomap_dir);
      for (const model::ClassModel& c : m->classes()) {
        const std::string file = *octomap_dir + "/" + c.name + "." + *format;
        occupancy::WriteOctomapFile(file, *c.swept_volume);
        std::cout << "wrote " << file << "\n";
      }
    }
    return kExitOk;
  };
}

}  // namespace foresight::client
