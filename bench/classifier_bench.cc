// Online classifier update per posture (8 classes, speed mixtures / phase chains of 20-component
// [t, q] GMMs, with and without the hand-displacement companion; random models and models
// trained on the synthetic library) against a from-scratch rescoring of the whole prefix (the
// baseline, same run).
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include "core/model/recognizer.h"
#include "core/model/training.h"
#include "core/motion/synth.h"
#include "core/prediction/classifier.h"
#include "core/prediction/gmm.h"

namespace foresight::prediction {
namespace {

constexpr int kClasses = 8;
constexpr int kComponents = 20;
constexpr int kDof = 12;

// A random GMM over [phase, dof features] localised along the phase, as trained ones are.
Gmm RandomJointGmm(std::mt19937_64& rng, int dof = kDof, int components = kComponents) {
  std::normal_distribution<double> n01(0.0, 1.0);
  Eigen::VectorXd w = Eigen::VectorXd::Constant(components, 1.0 / components);
  Eigen::MatrixXd mu(1 + dof, components);
  std::vector<Eigen::MatrixXd> cov;
  for (int k = 0; k < components; ++k) {
    mu(0, k) = 99.0 * k / (components - 1);
    for (int d = 1; d <= dof; ++d) mu(d, k) = 0.3 * n01(rng);
    Eigen::MatrixXd a = Eigen::MatrixXd::Random(1 + dof, 1 + dof) * 0.05;
    Eigen::MatrixXd s = a * a.transpose() + 1e-3 * Eigen::MatrixXd::Identity(1 + dof, 1 + dof);
    s(0, 0) += 20.0;
    cov.push_back(s);
  }
  return Gmm(w, mu, cov);
}

// The classes' joint GMMs of every benchmark classifier.
std::vector<Gmm> ClassGmms() {
  std::mt19937_64 rng(1);
  std::vector<Gmm> gmms;
  gmms.reserve(kClasses);
  for (int c = 0; c < kClasses; ++c) gmms.push_back(RandomJointGmm(rng));
  return gmms;
}

// A speed mixture (default hypotheses) per class. cpu_dispatch false: the portable whitening
// kernel even where the CPU has AVX2 and FMA. outlier_weight > 0: an outlier model pooled over
// the classes, applied per hypothesis or per class. hand_weight > 0: with a hand-displacement
// companion of that weight shaped as `foresight train` builds it by default (a 10-component
// [phase, 3] speed mixture per class over half the speed hypotheses, the same outlier
// settings).
std::shared_ptr<const ClassifierModel> Model(bool cpu_dispatch = true, double outlier_weight = 0.0,
                                             bool per_hypothesis = true, double hand_weight = 0.0) {
  const std::vector<Gmm> gmms = ClassGmms();
  auto m = std::make_shared<ClassifierModel>();
  SpeedMixtureParams p;
  p.cpu_dispatch = cpu_dispatch;
  std::vector<const Gmm*> joints;
  for (const Gmm& g : gmms) {
    m->mixtures.emplace_back(g, 1.0, 99.0, p);
    joints.push_back(&g);
  }
  if (outlier_weight > 0.0) m->outliers = {OutlierModel::Pooled(joints, outlier_weight)};
  m->outlier_per_hypothesis = per_hypothesis;
  if (hand_weight > 0.0) {
    std::mt19937_64 rng(5);
    std::vector<Gmm> hand_gmms;
    hand_gmms.reserve(kClasses);
    for (int c = 0; c < kClasses; ++c) {
      hand_gmms.push_back(RandomJointGmm(rng, 3, model::ClassifierConfig().hand_components));
    }
    auto hand = std::make_shared<ClassifierModel>();
    hand->features = FeatureKind::kHandDisplacement;
    SpeedMixtureParams hp = p;
    hp.hypotheses = (p.hypotheses + 1) / 2;
    std::vector<const Gmm*> hand_joints;
    for (const Gmm& g : hand_gmms) {
      hand->mixtures.emplace_back(g, 1.0, 99.0, hp);
      hand_joints.push_back(&g);
    }
    if (outlier_weight > 0.0) hand->outliers = {OutlierModel::Pooled(hand_joints, outlier_weight)};
    hand->outlier_per_hypothesis = per_hypothesis;
    m->companion = hand;
    m->companion_weight = hand_weight;
  }
  return m;
}

// Postures seen every 0.02 s: random ones (kind 0, far from every class), or a motion of class
// 0 at the nominal speed (kind 1: the nearest-phase component's mean plus 0.02 noise, so one
// class fits and the others do not, as in a live stream).
Eigen::MatrixXd Stream(int n, int kind = 0) {
  std::mt19937_64 rng(2);
  std::normal_distribution<double> n01(0.0, 0.3);
  std::normal_distribution<double> jitter(0.0, 0.02);
  const Gmm g = ClassGmms().front();
  Eigen::MatrixXd q(kDof, n);
  for (int i = 0; i < n; ++i) {
    if (kind == 0) {
      for (int d = 0; d < kDof; ++d) q(d, i) = n01(rng);
      continue;
    }
    const double phase = 30.0 * 0.02 * i;  // SpeedMixtureParams::index_rate 30 per s
    Eigen::Index nearest = 0;
    (g.means().row(0).array() - phase).abs().minCoeff(&nearest);
    for (int d = 0; d < kDof; ++d) q(d, i) = g.means()(1 + d, nearest) + jitter(rng);
  }
  return q;
}

// Round 1's classifier: a 25-state phase chain per class.
std::shared_ptr<const ClassifierModel> ChainModel() {
  std::mt19937_64 rng(1);
  auto m = std::make_shared<ClassifierModel>();
  PhaseChainParams p;  // 25 states
  for (int c = 0; c < kClasses; ++c) m->chains.emplace_back(RandomJointGmm(rng), 0.0, 99.0, p);
  return m;
}

// Baseline: log p(t, q) of every speed hypothesis from scratch with Gmm::LogDensity (a full
// 13-D Cholesky solve per component and hypothesis), no precomputed conditionals, no pruning.
void BM_FromScratchJointDensity(benchmark::State& state) {
  std::mt19937_64 rng(1);
  std::vector<Gmm> gmms;
  gmms.reserve(kClasses);
  for (int c = 0; c < kClasses; ++c) gmms.push_back(RandomJointGmm(rng));
  const SpeedMixtureParams p;
  const Eigen::MatrixXd q = Stream(100);
  Eigen::VectorXd x(1 + kDof);
  int i = 0;
  for (auto _ : state) {
    if (i == 100) i = 0;
    double sum = 0.0;
    for (int c = 0; c < kClasses; ++c) {
      for (int k = 0; k < p.hypotheses; ++k) {
        const double s =
            std::exp(std::log(p.min_speed) +
                     (std::log(p.max_speed) - std::log(p.min_speed)) * k / (p.hypotheses - 1.0));
        x(0) = std::min(99.0, s * i);
        x.tail(kDof) = q.col(i);
        sum += gmms[c].LogDensity(x);
      }
    }
    benchmark::DoNotOptimize(sum);
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_FromScratchJointDensity);

// One Update of `model` per iteration (a 100-posture motion, restarted when done).
// One Update of `model` per iteration over Stream(100, state.range(0)), restarted when done.
void UpdateLoop(benchmark::State& state, const std::shared_ptr<const ClassifierModel>& model) {
  const Eigen::MatrixXd q = Stream(100, static_cast<int>(state.range(0)));
  MotionClassifier c(model);
  int i = 0;
  for (auto _ : state) {
    if (i == 100) {
      c.Reset();
      i = 0;
    }
    benchmark::DoNotOptimize(c.Update(0.02 * i, q.col(i)));
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
}

// Without the outlier model. Arg 0: random postures; 1: a class-0 motion.
void BM_ClassifierUpdate(benchmark::State& state) { UpdateLoop(state, Model()); }
BENCHMARK(BM_ClassifierUpdate)->Arg(0)->Arg(1);

// The same with the portable whitening kernel (the baseline of the AVX2 one, same run).
void BM_ClassifierUpdatePortable(benchmark::State& state) { UpdateLoop(state, Model(false)); }
BENCHMARK(BM_ClassifierUpdatePortable)->Arg(0)->Arg(1);

// With the outlier model at 1e-8: per speed hypothesis (the production default; the densities
// it floors are skipped), and per class.
void BM_ClassifierUpdateWithOutliers(benchmark::State& state) {
  UpdateLoop(state, Model(true, 1e-8, true));
}
BENCHMARK(BM_ClassifierUpdateWithOutliers)->Arg(0)->Arg(1);
void BM_ClassifierUpdateWithOutliersPerClass(benchmark::State& state) {
  UpdateLoop(state, Model(true, 1e-8, false));
}
BENCHMARK(BM_ClassifierUpdateWithOutliersPerClass)->Arg(0)->Arg(1);
// The served default: outliers per hypothesis and the hand-displacement companion at 0.5.
void BM_ClassifierUpdateWithHand(benchmark::State& state) {
  UpdateLoop(state, Model(true, 1e-8, true, 0.5));
}
BENCHMARK(BM_ClassifierUpdateWithHand)->Arg(0)->Arg(1);

// Models trained the way `foresight train` does (20 components, relative pelvis features,
// outliers per hypothesis) on the synthetic library, without (index 0) and with (index 1) the
// hand-displacement companion at its default weight: the update as served, on postures that
// fit the models as a live person's do.
struct Trained {
  motion::MotionLibrary library;
  std::shared_ptr<const prediction::ClassifierModel> models[2];
};
const Trained& TrainedModels() {
  static const Trained trained = [] {
    Trained t;
    t.library = motion::SynthesizeLibrary(motion::SynthParams{});
    for (int hand = 0; hand < 2; ++hand) {
      model::TrainingParams tp;
      tp.threads = 2;
      tp.classifier.calibrate = false;
      if (hand == 0) tp.classifier.hand_weight = 0.0;
      t.models[hand] = model::ClassifierFromModel(*model::TrainMotionModel(t.library, tp));
    }
    return t;
  }();
  return trained;
}

// Arg: 0 = posture experts only, 1 = with the hand companion. Streams every motion of class 3
// at its recorded timestamps.
void BM_TrainedClassifierUpdate(benchmark::State& state) {
  const Trained& t = TrainedModels();
  const std::vector<motion::Trajectory>& motions = t.library.classes[3].trajectories;
  MotionClassifier c(t.models[state.range(0)]);
  size_t m = 0;
  int i = 0;
  for (auto _ : state) {
    if (i == motions[m].size()) {
      c.Reset();
      i = 0;
      m = (m + 1) % motions.size();
    }
    benchmark::DoNotOptimize(c.Update(motions[m].time(i), motions[m].q.col(i)));
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_TrainedClassifierUpdate)->Arg(0)->Arg(1);

// The same with round 1's phase chains.
void BM_ChainUpdate(benchmark::State& state) {
  const auto model = ChainModel();
  const Eigen::MatrixXd q = Stream(100);
  MotionClassifier c(model);
  int i = 0;
  for (auto _ : state) {
    if (i == 100) {
      c.Reset();
      i = 0;
    }
    benchmark::DoNotOptimize(c.Update(0.02 * i, q.col(i)));
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_ChainUpdate);

// Baseline: score the prefix of `range(0)` postures from scratch (what a non-incremental
// classifier pays for the newest posture).
void BM_RescorePrefix(benchmark::State& state) {
  const auto model = Model();
  const int n = static_cast<int>(state.range(0));
  const Eigen::MatrixXd q = Stream(n);
  for (auto _ : state) {
    MotionClassifier c(model);
    for (int i = 0; i < n; ++i) c.Update(0.02 * i, q.col(i));
    benchmark::DoNotOptimize(c.scores().data());
  }
}
BENCHMARK(BM_RescorePrefix)->Arg(10)->Arg(50)->Arg(100);

// The posterior after an update (calibrated softmax).
void BM_Posterior(benchmark::State& state) {
  auto m = std::make_shared<ClassifierModel>(*Model());
  m->calibration.calibrated = true;
  m->calibration.log_scale = -5.0;
  MotionClassifier c(m);
  const Eigen::MatrixXd q = Stream(30);
  for (int i = 0; i < 30; ++i) c.Update(0.02 * i, q.col(i));
  for (auto _ : state) benchmark::DoNotOptimize(c.Posterior());
}
BENCHMARK(BM_Posterior);

}  // namespace
}  // namespace foresight::prediction

BENCHMARK_MAIN();
