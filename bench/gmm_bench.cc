// FitGmm on the authors' recordings: every class of iros8 and rafi8, 20 components over
// [time, 12 DoF] with time = sample index 0..99 (scaled by kTimeScale for k-means), as the
// training pipeline does it. Reports per library the fit time (all 8 classes, one thread and
// the caller's two), the EM iterations and the mean log-likelihood per posture in the original
// [index, 12 DoF] units, so it compares with the scikit-learn peer's figure.
//
// Baselines measured in the same run: exact EM (no responsibility cutoff, so no pruned E-step
// or sparse M-step) as a counter on every single-thread run, and, with --peer, the peer itself
// (../shared/peers/sklearn_gmm_loo.py --fit-only, about 9 s per library). Ratios use CPU time
// (cpu_s: one more single-thread pass timed on the thread's CPU clock), because the machine is
// shared and wall time measures the neighbours.
//
//   gmm_bench [--peer] [--benchmark_filter=...]
#include <benchmark/benchmark.h>
#include <sys/resource.h>
#include <time.h>

#include <Eigen/Core>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/motion/library.h"
#include "core/prediction/gmm.h"

namespace foresight::prediction {
namespace {

// Time scale for the fit: t = kTimeScale * index keeps time from dominating k-means distances
// (raw index variance ~833 against joint variances 1e-4..0.6). The density of the scaled data
// is a^-1 times the original's, so log(a) is added back when reporting.
constexpr double kTimeScale = 0.02;
constexpr int kComponents = 20;

struct LibraryData {
  std::vector<Eigen::MatrixXd> classes;  // per class: 13 x N, rows [a t; q]
  std::string error;
};

const LibraryData& Library(const std::string& name) {
  static std::map<std::string, std::unique_ptr<LibraryData>> cache;
  std::unique_ptr<LibraryData>& entry = cache[name];
  if (entry) return *entry;
  entry = std::make_unique<LibraryData>();
  try {
    const motion::MotionLibrary lib =
        motion::LoadLibrary(std::string(FORESIGHT_DATA_DIR) + "/" + name);
    for (const motion::MotionClass& c : lib.classes) {
      int n = 0;
      for (const motion::Trajectory& t : c.trajectories) n += t.size();
      Eigen::MatrixXd x(1 + motion::kHumanDof, n);
      int j = 0;
      for (const motion::Trajectory& t : c.trajectories) {
        for (int i = 0; i < t.size(); ++i, ++j) {
          x(0, j) = kTimeScale * t.time(i);
          x.block(1, j, motion::kHumanDof, 1) = t.q.col(i);
        }
      }
      entry->classes.push_back(std::move(x));
    }
  } catch (const std::exception& e) {
    entry->error = e.what();
  }
  return *entry;
}

struct LibraryFit {
  double mean_ll = 0.0;     // mean over classes of the per-posture mean, original units
  double iterations = 0.0;  // mean EM iterations per class
  int reseeds = 0;
};

LibraryFit FitAll(const LibraryData& lib, const GmmFitParams& p, int threads) {
  std::vector<double> ll(lib.classes.size());
  std::vector<int> iterations(lib.classes.size());
  std::vector<int> reseeds(lib.classes.size());
  auto work = [&](int first) {
    for (size_t c = first; c < lib.classes.size(); c += threads) {
      const GmmFitResult r = FitGmm(lib.classes[c], p);
      ll[c] = r.mean_log_likelihood;
      iterations[c] = r.iterations;
      reseeds[c] = r.reseeded_components;
    }
  };
  if (threads == 1) {
    work(0);
  } else {
    std::vector<std::thread> pool;
    pool.reserve(threads);
    for (int t = 0; t < threads; ++t) pool.emplace_back(work, t);
    for (std::thread& t : pool) t.join();
  }
  LibraryFit out;
  for (size_t c = 0; c < ll.size(); ++c) {
    out.mean_ll += ll[c] + std::log(kTimeScale);
    out.iterations += iterations[c];
    out.reseeds += reseeds[c];
  }
  out.mean_ll /= static_cast<double>(ll.size());
  out.iterations /= static_cast<double>(ll.size());
  return out;
}

// CPU time of the calling thread, s (the machine is shared: wall time measures the neighbours).
double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// CPU time used by finished child processes, s.
double ChildrenCpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_CHILDREN, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// The peer's "fit 8 classes: X s; mean log-likelihood per posture Y", per library.
struct PeerResult {
  bool ok = false;
  double fit_s = 0.0;  // the peer's own wall-clock figure for its fits
  double cpu_s = 0.0;  // CPU time of the whole peer process (includes loading the CSVs)
  double mean_ll = 0.0;
};
std::map<std::string, PeerResult> g_peer;

void RunPeer(const std::string& name) {
  const std::string cmd = std::string("/usr/bin/python3 ") + FORESIGHT_PEER_SCRIPT + " " +
                          FORESIGHT_DATA_DIR + "/" + name + " --fit-only 2>/dev/null";
  const double cpu0 = ChildrenCpuSeconds();
  std::FILE* pipe = popen(cmd.c_str(), "r");
  if (pipe == nullptr) return;
  char line[512];
  PeerResult r;
  while (std::fgets(line, sizeof(line), pipe) != nullptr) {
    int classes = 0;
    if (std::sscanf(line, "fit %d classes: %lf s; mean log-likelihood per posture %lf", &classes,
                    &r.fit_s, &r.mean_ll) == 3) {
      r.ok = true;
    }
  }
  pclose(pipe);
  r.cpu_s = ChildrenCpuSeconds() - cpu0;
  g_peer[name] = r;
  std::fprintf(stderr, "peer %s: %s\n", name.c_str(),
               r.ok ? (std::to_string(r.fit_s) + " s fit (wall), " + std::to_string(r.cpu_s) +
                       " s CPU, mean LL " + std::to_string(r.mean_ll))
                          .c_str()
                    : "did not run (python3-sklearn missing?)");
}

GmmFitParams Params(double floor, double tolerance) {
  GmmFitParams p;
  p.components = kComponents;
  p.covariance_floor = floor;
  p.tolerance = tolerance;
  return p;
}

void BM_FitLibrary(benchmark::State& state, const std::string& name, double floor, double tolerance,
                   int threads) {
  const LibraryData& lib = Library(name);
  if (!lib.error.empty() || lib.classes.empty()) {
    state.SkipWithError(("no library " + name + ": " + lib.error).c_str());
    return;
  }
  const GmmFitParams p = Params(floor, tolerance);
  LibraryFit fit;
  for (auto _ : state) {
    fit = FitAll(lib, p, threads);
    // The const overload: benchmark 1.7's read-write DoNotOptimize can mangle a double.
    const double& ll = fit.mean_ll;
    benchmark::DoNotOptimize(ll);
  }
  state.counters["mean_ll"] = fit.mean_ll;
  state.counters["em_iters"] = fit.iterations;
  state.counters["reseeds"] = fit.reseeds;
  state.counters["classes"] = static_cast<double>(lib.classes.size());
  if (threads != 1) return;
  // Same-run baselines, timed once each outside the measured loop.
  double t0 = ThreadCpuSeconds();
  const LibraryFit ours = FitAll(lib, p, 1);
  const double ours_s = ThreadCpuSeconds() - t0;
  GmmFitParams exact = p;
  exact.responsibility_cutoff = 0.0;
  t0 = ThreadCpuSeconds();
  const LibraryFit exact_fit = FitAll(lib, exact, 1);
  const double exact_s = ThreadCpuSeconds() - t0;
  const double& ours_ll = ours.mean_ll;
  benchmark::DoNotOptimize(ours_ll);
  state.counters["cpu_s"] = ours_s;
  state.counters["exact_em_cpu_s"] = exact_s;
  state.counters["exact_em_ll"] = exact_fit.mean_ll;
  state.counters["x_vs_exact"] = exact_s / ours_s;
  const auto peer = g_peer.find(name);
  if (peer != g_peer.end() && peer->second.ok) {
    state.counters["peer_fit_s"] = peer->second.fit_s;
    state.counters["peer_cpu_s"] = peer->second.cpu_s;
    state.counters["peer_ll"] = peer->second.mean_ll;
    state.counters["x_vs_peer_cpu"] = peer->second.cpu_s / ours_s;
  }
}

}  // namespace
}  // namespace foresight::prediction

int main(int argc, char** argv) {
  using foresight::prediction::BM_FitLibrary;
  bool peer = false;
  std::vector<char*> args;
  for (int i = 0; i < argc; ++i) {
    if (std::strcmp(argv[i], "--peer") == 0) {
      peer = true;
    } else {
      args.push_back(argv[i]);
    }
  }
  int n = static_cast<int>(args.size());
  benchmark::Initialize(&n, args.data());
  if (benchmark::ReportUnrecognizedArguments(n, args.data())) return 1;
  for (const char* lib : {"iros8", "rafi8"}) {
    if (peer) foresight::prediction::RunPeer(lib);
    // floor 1e-4 = the peer's reg_covar; 1e-5 = the authors' value (the default).
    for (const double floor : {1e-4, 1e-5}) {
      for (const double tol : {1e-3, 1e-4}) {
        char label[96];
        std::snprintf(label, sizeof(label), "FitLibrary/%s/floor:%g/tol:%g", lib, floor, tol);
        benchmark::RegisterBenchmark(label, BM_FitLibrary, std::string(lib), floor, tol, 1)
            ->Unit(benchmark::kMillisecond)
            ->MinTime(1.0);
      }
    }
    char label[96];
    std::snprintf(label, sizeof(label), "FitLibraryTwoThreads/%s/floor:1e-05/tol:0.001", lib);
    benchmark::RegisterBenchmark(label, BM_FitLibrary, std::string(lib), 1e-5, 1e-3, 2)
        ->Unit(benchmark::kMillisecond)
        ->MinTime(1.0)
        ->UseRealTime();
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
