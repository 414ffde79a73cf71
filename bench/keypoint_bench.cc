// Fitting the 12-DoF human model to one Azure Kinect keypoint frame (14 fitted joints, 0.015 m
// noise, each keypoint missing with probability 0.1), warm-started along a motion as a session
// does, and cold-started (no previous fit). The baseline, same run: one evaluation of the
// landmarks' positions and Jacobian (what one Gauss-Newton iteration costs at least); the fits
// report it as "x_jacobian", and their wall time per fit as "us_per_fit" (the budget is 50 us;
// on a shared machine the CPU column is the steadier figure: one iteration is one fit).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "core/motion/keypoint_fit.h"
#include "core/motion/library.h"
#include "core/motion/synth.h"

namespace foresight::motion {
namespace {

// Motions to stream: 16 synthetic ones (arg 0), or 16 of iros8 and rafi8 when the recordings are
// present (arg 1; empty otherwise).
const std::vector<Trajectory>& Motions(int source) {
  static const std::vector<std::vector<Trajectory>> kMotions = [] {
    std::vector<std::vector<Trajectory>> out(2);
    SynthParams p;
    p.per_class = 2;
    for (const MotionClass& c : SynthesizeLibrary(p).classes) {
      for (const Trajectory& t : c.trajectories) out[0].push_back(t);
    }
    for (const char* name : {"iros8", "rafi8"}) {
      const std::string dir = std::string(FORESIGHT_DATA_DIR) + "/" + name;
      if (!std::filesystem::exists(dir)) continue;
      for (const MotionClass& c : LoadLibrary(dir).classes) out[1].push_back(c.trajectories[3]);
    }
    return out;
  }();
  return kMotions[static_cast<std::size_t>(source)];
}

// Every posture of the motions as a noisy Azure Kinect frame with dropouts; `starts` marks the
// first frame of each motion.
struct Frames {
  std::vector<KeypointFrame> frames;
  std::vector<double> times;
  std::vector<bool> starts;
};
Frames Render(int source) {
  const HumanModel model;
  std::mt19937_64 rng(1);
  std::normal_distribution<double> noise(0.0, 0.015);
  std::bernoulli_distribution missing(0.1);
  Frames out;
  for (const Trajectory& t : Motions(source)) {
    for (int i = 0; i < t.size(); ++i) {
      KeypointFrame f = RenderKeypoints(model, AzureKinectJointSet(), t.q.col(i));
      for (Eigen::Index j = 0; j < f.p.cols(); ++j) {
        for (int c = 0; c < 3; ++c) f.p(c, j) += noise(rng);
        if (missing(rng)) f.confidence(j) = 0.0;
      }
      out.frames.push_back(std::move(f));
      out.times.push_back(0.03 * i);
      out.starts.push_back(i == 0);
    }
  }
  return out;
}

double& JacobianSeconds() {
  static double seconds = 0.0;
  return seconds;
}

// Baseline: positions and Jacobian of the 14 fitted landmarks at one posture.
void BM_LandmarkJacobian(benchmark::State& state) {
  const HumanModel model;
  std::vector<BodyPoint> points;
  for (const JointSet::Joint& j : AzureKinectJointSet().joints) {
    if (!j.landmark.empty()) points.push_back(model.Landmark(j.landmark));
  }
  const Trajectory& t = Motions(0).front();
  Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(points.size()));
  Eigen::MatrixXd J(3 * points.size(), kHumanDof);
  int i = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    model.PointJacobian(t.q.col(i), 1.0, points, p, J);
    benchmark::DoNotOptimize(J.data());
    i = (i + 1) % t.size();
  }
  JacobianSeconds() = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() /
                      static_cast<double>(state.iterations());
}
BENCHMARK(BM_LandmarkJacobian);

// One fit per iteration. warm: along the motions (a new fitter, outside the timing, at each
// motion's first frame); cold: every frame with a fresh fitter's generic starts.
void Fit(benchmark::State& state, bool warm) {
  const int source = static_cast<int>(state.range(0));
  const Frames frames = Render(source);
  if (frames.frames.empty()) {
    state.SkipWithError("the recordings are not present");
    return;
  }
  const HumanModel model;
  auto fresh = [&] { return KeypointFitter(model, AzureKinectJointSet(), {}, 1.0); };
  KeypointFitter fitter = fresh();
  std::size_t i = 0;
  int iterations = 0;
  int fitted = 0;
  int timed = 0;
  double seconds = 0.0;
  for (auto _ : state) {
    if (i == frames.frames.size()) i = 0;
    if (!warm || frames.starts[i]) {
      state.PauseTiming();
      fitter = fresh();
      if (warm) (void)fitter.Fit(frames.times[i], frames.frames[i]);
      ++i;
      state.ResumeTiming();
      if (warm) continue;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const KeypointFitResult fit = fitter.Fit(frames.times[i], frames.frames[i]);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    benchmark::DoNotOptimize(fit.q.data());
    iterations += fit.iterations;
    fitted += fit.status == KeypointFitStatus::kFitted;
    ++timed;
    ++i;
  }
  const double n = std::max(1, timed);
  state.counters["us_per_fit"] = 1e6 * seconds / n;
  state.counters["iterations"] = iterations / n;
  state.counters["fitted"] = fitted / n;
  if (JacobianSeconds() > 0.0) state.counters["x_jacobian"] = seconds / n / JacobianSeconds();
}

// Arg 0: synthetic motions; 1: the recordings.
void BM_KeypointFitWarm(benchmark::State& state) { Fit(state, true); }
BENCHMARK(BM_KeypointFitWarm)->Arg(0)->Arg(1);
void BM_KeypointFitCold(benchmark::State& state) { Fit(state, false); }
BENCHMARK(BM_KeypointFitCold)->Arg(0)->Arg(1);

}  // namespace
}  // namespace foresight::motion

BENCHMARK_MAIN();
