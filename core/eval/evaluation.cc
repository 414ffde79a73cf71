#include "core/eval/evaluation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iomanip>
#include <limits>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/common/clock.h"
#include "core/common/csv.h"
#include "core/common/demand.h"
#include "core/common/parallel_for.h"
#include "core/common/xml.h"
#include "core/model/recognizer.h"
#include "core/model/training.h"

namespace foresight::eval {
namespace {

using Clock = common::SteadyClock;

using model::StreamScores;

// One test trajectory's outcome.
struct TestOutcome {
  int label = 0;
  int index = 0;        // within its class
  std::string source;   // the trajectory's
  int fold = 0;         // calibration fold
  StreamScores plain;   // as recorded (what calibration is fitted on)
  StreamScores warped;  // with the time warp (== plain when the warp is 1)
};

void CheckParams(const EvalParams& p) {
  model::ValidateClassifierConfig(p.classifier);
  if (p.keypoints) ValidateKeypointInputParams(*p.keypoints);
  if (!(p.time_warp > 0.0) || !std::isfinite(p.time_warp)) {
    throw std::invalid_argument("time warp must be a finite factor > 0, got " +
                                std::to_string(p.time_warp));
  }
  if (p.calibration_folds < 2) {
    throw std::invalid_argument("calibration folds must be >= 2, got " +
                                std::to_string(p.calibration_folds));
  }
  if (p.threads < 1)
    throw std::invalid_argument("threads must be >= 1, got " + std::to_string(p.threads));
  if (p.samples_per_trajectory < 2) {
    throw std::invalid_argument("samples per trajectory must be >= 2, got " +
                                std::to_string(p.samples_per_trajectory));
  }
  if (p.fractions.empty()) throw std::invalid_argument("no observed fractions to report");
  for (double f : p.fractions) {
    if (!(f > 0.0 && f <= 1.0)) {
      throw std::invalid_argument("observed fraction " + std::to_string(f) + " is outside (0, 1]");
    }
  }
}

using common::ParallelFor;

// The test stream of `test` (task k): as recorded, time-warped, or through keypoints (filling
// *keypoints); `plain` is its unwarped recorded stream, reused when nothing changes it. Frames
// at frame_period s.
StreamScores TestStream(const std::shared_ptr<const prediction::ClassifierModel>& model,
                        const motion::Trajectory& test, const EvalParams& params,
                        double frame_period, int k, const StreamScores* plain,
                        KeypointTrajectory* keypoints) {
  if (!params.keypoints && params.time_warp == 1.0 && plain != nullptr) return *plain;
  const motion::Trajectory moved =
      params.time_warp == 1.0 ? test : TimeWarp(test, params.time_warp);
  if (!params.keypoints) {
    return model::StreamPrefixes(model, moved, params.fractions, frame_period);
  }
  *keypoints = FitThroughKeypoints(motion::HumanModel(), moved, *params.keypoints, frame_period,
                                   static_cast<std::uint64_t>(k));
  return model::StreamPrefixes(model, keypoints->fitted, params.fractions, frame_period,
                               &keypoints->accepted);
}

std::vector<prediction::CalibrationSample> Samples(const std::vector<TestOutcome>& tests,
                                                   int exclude_fold,
                                                   prediction::CalibrationKey key) {
  std::vector<prediction::CalibrationSample> out;
  for (const TestOutcome& t : tests) {
    if (t.fold != exclude_fold) model::AppendCalibrationSamples(t.plain, t.label, key, &out);
  }
  return out;
}

// The strict argmax of raw scores: the class scoring above every other, -1 for a tie.
int StrictArgmax(const Eigen::VectorXd& s) {
  Eigen::Index top = 0;
  for (Eigen::Index c = 1; c < s.size(); ++c) {
    if (s(c) > s(top)) top = c;
  }
  for (Eigen::Index c = 0; c < s.size(); ++c) {
    if (c != top && !(s(top) > s(c))) return -1;
  }
  return static_cast<int>(top);
}

// Metrics per fraction of the warped streams, each calibrated by `calibration_of(test)`, into
// result->rows, and what each test showed into result->outcomes.
template <typename CalibrationOf>
void Tabulate(const std::vector<TestOutcome>& tests, const std::vector<double>& fractions,
              int classes, const CalibrationOf& calibration_of, EvalResult* result) {
  std::vector<int> labels;
  result->outcomes.assign(tests.size(), TrajectoryOutcome{});
  for (size_t i = 0; i < tests.size(); ++i) {
    labels.push_back(tests[i].label);
    TrajectoryOutcome& o = result->outcomes[i];
    o.label = tests[i].label;
    o.index = tests[i].index;
    o.source = tests[i].source;
    o.fold = tests[i].fold;
    o.predicted.resize(fractions.size());
    o.posterior.resize(fractions.size());
    o.scores = tests[i].warped.scores;
    o.postures = tests[i].warped.distinct;
    o.progress = tests[i].warped.progress;
  }
  result->rows.clear();
  for (size_t f = 0; f < fractions.size(); ++f) {
    Eigen::MatrixXd post(static_cast<Eigen::Index>(tests.size()), classes);
    for (size_t i = 0; i < tests.size(); ++i) {
      const prediction::Calibration& cal = calibration_of(tests[i]);
      TrajectoryOutcome& o = result->outcomes[i];
      o.posterior[f] = prediction::CalibratedPosterior(cal, tests[i].warped.scores[f],
                                                       tests[i].warped.Coordinate(f, cal.key));
      // Recognition is a strict argmax of the raw scores (ties are errors), independent of the
      // calibration (a monotone map per sample, but it could merge near-ties numerically).
      o.predicted[f] = StrictArgmax(tests[i].warped.scores[f]);
      post.row(static_cast<Eigen::Index>(i)) = o.posterior[f].transpose();
    }
    FractionMetrics m = ComputeMetrics(post, labels);
    m.fraction = fractions[f];
    int correct = 0;
    for (const TrajectoryOutcome& o : result->outcomes) correct += o.predicted[f] == o.label;
    m.recognition = static_cast<double>(correct) / static_cast<double>(tests.size());
    result->rows.push_back(m);
  }
}

// One test trajectory: class `label`, trajectory `index` of that class.
struct Task {
  int label;
  int index;
};

std::vector<Task> EveryTrajectory(const motion::MotionLibrary& library) {
  std::vector<Task> tasks;
  for (int c = 0; c < static_cast<int>(library.classes.size()); ++c) {
    for (int i = 0; i < static_cast<int>(library.classes[c].trajectories.size()); ++i) {
      tasks.push_back({c, i});
    }
  }
  return tasks;
}

// The classifiers of leave-one-out: every class's GMMs fitted on the whole library, and per
// held-out trajectory the classifier whose own class's GMMs are refitted without it
// (warm-started from the full fit) while the other classes keep theirs.
class FoldModels {
 public:
  // `config`: params.classifier resolved on `library`.
  FoldModels(const motion::MotionLibrary& library, const EvalParams& params,
             const model::ClassifierConfig& config)
      : library_(library),
        config_(config),
        spt_(params.samples_per_trajectory),
        time_scale_(config.time_scale),
        phase_end_(config.time_scale * (params.samples_per_trajectory - 1)),
        fit_(model::ClassifierFitParams(params.gmm, config)),
        hand_fit_(model::HandFitParams(params.gmm, config)) {
    const int classes = static_cast<int>(library.classes.size());
    full_.resize(classes);
    ParallelFor(classes, params.threads, nullptr, [&](int c) {
      const prediction::UniqueColumns u = prediction::DeduplicateColumns(
          model::ClassTrainingData(library.classes[c], spt_, time_scale_, config_.relative_dofs));
      full_[c] =
          std::make_shared<const prediction::Gmm>(prediction::FitGmm(u.data, u.counts, fit_).gmm);
    });
    full_model_.relative_dofs = config_.relative_dofs;
    full_model_.progress_step = config_.progress_step;
    for (int c = 0; c < classes; ++c) {
      model::AddExperts(*full_[c], config_, time_scale_, phase_end_, &full_model_);
    }
    if (!(config_.hand_weight > 0.0)) return;
    full_hand_.resize(classes);
    ParallelFor(classes, params.threads, nullptr, [&](int c) {
      const prediction::UniqueColumns u = prediction::DeduplicateColumns(
          model::HandTrainingData(library.classes[c], spt_, time_scale_));
      full_hand_[c] = std::make_shared<const prediction::Gmm>(
          prediction::FitGmm(u.data, u.counts, hand_fit_).gmm);
    });
    full_model_.companion = HandCompanion(-1, nullptr);
    full_model_.companion_weight = config_.hand_weight;
  }

  // The classifier of the fold that holds out `task`.
  [[nodiscard]] std::shared_ptr<const prediction::ClassifierModel> Without(const Task& task) const {
    const motion::MotionClass& cls = library_.classes[task.label];
    motion::MotionClass rest;
    rest.name = cls.name;
    for (int i = 0; i < static_cast<int>(cls.trajectories.size()); ++i) {
      if (i != task.index) rest.trajectories.push_back(cls.trajectories[i]);
    }
    const prediction::UniqueColumns u = prediction::DeduplicateColumns(
        model::ClassTrainingData(rest, spt_, time_scale_, config_.relative_dofs));
    const prediction::Gmm refit =
        prediction::RefineGmm(*full_[task.label], u.data, u.counts, fit_).gmm;
    auto cm = std::make_shared<prediction::ClassifierModel>(full_model_);
    prediction::ClassifierModel own;
    model::AddExperts(refit, config_, time_scale_, phase_end_, &own);
    if (!own.chains.empty()) cm->chains[task.label] = own.chains.front();
    if (!own.mixtures.empty()) cm->mixtures[task.label] = own.mixtures.front();
    if (config_.outlier_weight > 0.0) {
      std::vector<const prediction::Gmm*> joints;
      for (size_t c = 0; c < full_.size(); ++c) {
        joints.push_back(static_cast<int>(c) == task.label ? &refit : full_[c].get());
      }
      cm->outliers = model::OutlierModels(joints, config_);
      cm->outlier_per_hypothesis = config_.outlier_per_hypothesis;
    }
    if (!full_hand_.empty()) {
      const prediction::UniqueColumns uh =
          prediction::DeduplicateColumns(model::HandTrainingData(rest, spt_, time_scale_));
      const prediction::Gmm hand_refit =
          prediction::RefineGmm(*full_hand_[task.label], uh.data, uh.counts, fit_).gmm;
      cm->companion = HandCompanion(task.label, &hand_refit);
    }
    return cm;
  }

 private:
  // The hand expert whose class `label` has the refitted hand GMM `refit` (label -1: every
  // class's full fit).
  [[nodiscard]] std::shared_ptr<const prediction::ClassifierModel> HandCompanion(
      int label, const prediction::Gmm* refit) const {
    std::vector<const prediction::Gmm*> gmms;
    for (size_t c = 0; c < full_hand_.size(); ++c) {
      gmms.push_back(static_cast<int>(c) == label ? refit : full_hand_[c].get());
    }
    return model::HandCompanion(gmms, config_, time_scale_, phase_end_);
  }

  const motion::MotionLibrary& library_;
  const model::ClassifierConfig config_;
  const int spt_;
  const double time_scale_;
  const double phase_end_;
  const prediction::GmmFitParams fit_;       // EM of the posture GMMs, and of every refit
  const prediction::GmmFitParams hand_fit_;  // EM of the hand GMMs' full fits
  std::vector<std::shared_ptr<const prediction::Gmm>> full_, full_hand_;
  prediction::ClassifierModel full_model_;
};

// Share of `draws` at least `observed`; NaN for no draws. A relative tolerance keeps a draw that
// equals the observed value up to rounding (its ECE summed in another order) counted.
double ShareAtLeast(const std::vector<double>& draws, double observed) {
  if (draws.empty()) return std::numeric_limits<double>::quiet_NaN();
  const double bar = observed - 1e-12 * std::max(1.0, std::abs(observed));
  const auto n = std::count_if(draws.begin(), draws.end(), [&](double d) { return d >= bar; });
  return static_cast<double>(n) / static_cast<double>(draws.size());
}

}  // namespace

FractionMetrics ComputeMetrics(const Eigen::Ref<const Eigen::MatrixXd>& posteriors,
                               const std::vector<int>& labels) {
  const Eigen::Index n = posteriors.rows();
  const Eigen::Index c = posteriors.cols();
  if (n == 0 || c == 0 || static_cast<size_t>(n) != labels.size()) {
    throw std::invalid_argument("ComputeMetrics: " + std::to_string(n) + " x " + std::to_string(c) +
                                " posteriors for " + std::to_string(labels.size()) + " labels");
  }
  constexpr int kBins = 10;
  std::vector<double> bin_conf(kBins, 0.0), bin_acc(kBins, 0.0), bin_n(kBins, 0.0);
  FractionMetrics m;
  m.trajectories = static_cast<int>(n);
  double correct = 0.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const int y = labels[static_cast<size_t>(i)];
    if (y < 0 || y >= c) {
      throw std::invalid_argument("ComputeMetrics: label " + std::to_string(y) + " outside [0, " +
                                  std::to_string(c) + ")");
    }
    Eigen::Index top = 0;
    const double conf = posteriors.row(i).maxCoeff(&top);
    // Strict: the true class must beat every other class.
    bool win = true;
    for (Eigen::Index k = 0; k < c; ++k) {
      if (k != y && !(posteriors(i, y) > posteriors(i, k))) win = false;
    }
    correct += win ? 1.0 : 0.0;
    const int b = std::clamp(static_cast<int>(std::ceil(conf * kBins)) - 1, 0, kBins - 1);
    bin_conf[b] += conf;
    bin_acc[b] += win ? 1.0 : 0.0;
    bin_n[b] += 1.0;
    double brier = 0.0;
    for (Eigen::Index k = 0; k < c; ++k) {
      const double d = posteriors(i, k) - (k == y ? 1.0 : 0.0);
      brier += d * d;
    }
    m.brier += brier;
    m.nll += -std::log(std::max(posteriors(i, y), 1e-300));
    m.mean_confidence += conf;
  }
  const double dn = static_cast<double>(n);
  m.recognition = correct / dn;
  m.recognition_min = m.recognition;
  m.recognition_max = m.recognition;
  m.brier /= dn;
  m.nll /= dn;
  m.mean_confidence /= dn;
  for (int b = 0; b < kBins; ++b) {
    if (bin_n[b] > 0) m.ece += std::abs(bin_acc[b] - bin_conf[b]) / dn;
  }
  // Sampling floor: the ECE of these posteriors against labels drawn from themselves (a
  // perfectly calibrated predictor), averaged over kDraws seeded draws.
  constexpr int kDraws = 200;
  std::mt19937_64 rng(20260613);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<int> bin_of(static_cast<size_t>(n));
  std::vector<Eigen::Index> top_of(static_cast<size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) {
    const double conf = posteriors.row(i).maxCoeff(&top_of[static_cast<size_t>(i)]);
    bin_of[static_cast<size_t>(i)] =
        std::clamp(static_cast<int>(std::ceil(conf * kBins)) - 1, 0, kBins - 1);
  }
  m.ece_null.assign(kDraws, 0.0);
  for (int draw = 0; draw < kDraws; ++draw) {
    std::vector<double> hits(kBins, 0.0);
    for (Eigen::Index i = 0; i < n; ++i) {
      const double u = unit(rng);
      double acc = 0.0;
      Eigen::Index y = c - 1;
      for (Eigen::Index k = 0; k < c; ++k) {
        acc += posteriors(i, k);
        if (u < acc) {
          y = k;
          break;
        }
      }
      if (y == top_of[static_cast<size_t>(i)]) hits[bin_of[static_cast<size_t>(i)]] += 1.0;
    }
    double& ece = m.ece_null[static_cast<size_t>(draw)];
    for (int b = 0; b < kBins; ++b) {
      if (bin_n[b] > 0) ece += std::abs(hits[b] - bin_conf[b]) / dn;
    }
    m.ece_floor += ece / kDraws;
  }
  m.ece_p = ShareAtLeast(m.ece_null, m.ece);
  return m;
}

motion::Trajectory TimeWarp(const motion::Trajectory& in, double factor) {
  if (!(factor > 0.0) || !std::isfinite(factor)) {
    throw std::invalid_argument("TimeWarp: factor must be finite and > 0, got " +
                                std::to_string(factor));
  }
  if (factor == 1.0) return in;
  const int n = static_cast<int>(std::lround(in.size() * factor));
  if (n < 2 || in.size() < 2) {
    throw std::invalid_argument("TimeWarp: " + std::to_string(in.size()) + " postures warped by " +
                                std::to_string(factor) + " leave " + std::to_string(n) +
                                " (need >= 2)");
  }
  motion::Trajectory out = motion::ResampleUniform(in, n);
  // Same nominal frame rate: the warped motion lasts `factor` times longer.
  if (in.timed) {
    const double period = in.duration() / (in.size() - 1);
    for (int i = 0; i < n; ++i) out.time(i) = in.time(0) + i * period;
  } else {
    for (int i = 0; i < n; ++i) out.time(i) = i;
  }
  out.source = in.source + " (time warp " + std::to_string(factor) + ")";
  return out;
}

EvalResult RunLeaveOneOut(const motion::MotionLibrary& library, const EvalParams& params,
                          const EvalProgress& progress) {
  CheckParams(params);
  const Clock::time_point start = Clock::now();
  const int classes = static_cast<int>(library.classes.size());
  if (classes < 2) {
    throw std::invalid_argument("leave-one-out needs >= 2 classes, the library has " +
                                std::to_string(classes));
  }
  for (const motion::MotionClass& c : library.classes) {
    if (c.trajectories.size() < 2) {
      throw std::invalid_argument("leave-one-out needs >= 2 trajectories per class; class '" +
                                  c.name + "' has " + std::to_string(c.trajectories.size()));
    }
  }
  EvalResult result;
  result.classes = classes;
  result.classifier =
      model::MeasureClassifier(library, params.samples_per_trajectory, params.classifier);
  const FoldModels folds(library, params, result.classifier);
  const std::vector<Task> tasks = EveryTrajectory(library);
  std::vector<TestOutcome> tests(tasks.size());
  std::vector<KeypointTrajectory> keypoint_tests(tasks.size());
  ParallelFor(static_cast<int>(tasks.size()), params.threads, progress, [&](int k) {
    const Task& task = tasks[k];
    const motion::Trajectory& test = library.classes[task.label].trajectories[task.index];
    const std::shared_ptr<const prediction::ClassifierModel> cm = folds.Without(task);
    TestOutcome& out = tests[k];
    out.label = task.label;
    out.index = task.index;
    out.source = test.source;
    out.fold = task.index % params.calibration_folds;
    const double period = result.classifier.frame_period;
    out.plain = model::StreamPrefixes(cm, test, params.fractions, period);
    out.warped = TestStream(cm, test, params, period, k, &out.plain, &keypoint_tests[k]);
  });

  // Cross-fitted calibration: each test's posterior uses parameters fitted without its fold.
  const model::ClassifierConfig& k = result.classifier;
  std::vector<prediction::Calibration> fold_calibration(params.calibration_folds);
  for (int f = 0; f < params.calibration_folds; ++f) {
    fold_calibration[f] =
        prediction::FitCalibration(Samples(tests, f, k.calibration_key), k.calibration_knots,
                                   k.calibration_key, k.calibration_loss);
  }
  result.calibration =
      prediction::FitCalibration(Samples(tests, -1, k.calibration_key), k.calibration_knots,
                                 k.calibration_key, k.calibration_loss);
  Tabulate(
      tests, params.fractions, classes,
      [&](const TestOutcome& t) { return fold_calibration[t.fold]; }, &result);
  for (const motion::MotionClass& c : library.classes) result.class_names.push_back(c.name);
  result.seed = params.gmm.seed;
  result.trajectories = static_cast<int>(tests.size());
  if (params.keypoints) {
    result.keypoint_fit = SummariseKeypointFits(keypoint_tests, *params.keypoints);
  }
  result.seconds = common::SecondsSince(start);
  return result;
}

EvalResult RunHoldout(const model::MotionModel& model, const motion::MotionLibrary& library,
                      const EvalParams& params, const EvalProgress& progress) {
  CheckParams(params);
  const Clock::time_point start = Clock::now();
  if (static_cast<int>(library.classes.size()) != model.num_classes()) {
    throw std::invalid_argument("the model has " + std::to_string(model.num_classes()) +
                                " classes, the library " + std::to_string(library.classes.size()));
  }
  const std::shared_ptr<const prediction::ClassifierModel> cm = model::ClassifierFromModel(model);
  const std::vector<Task> tasks = EveryTrajectory(library);
  if (tasks.empty()) throw std::invalid_argument("the library holds no trajectories");
  const double period = model.info().classifier.frame_period;
  std::vector<TestOutcome> tests(tasks.size());
  std::vector<KeypointTrajectory> keypoint_tests(tasks.size());
  ParallelFor(static_cast<int>(tasks.size()), params.threads, progress, [&](int k) {
    const motion::Trajectory& t = library.classes[tasks[k].label].trajectories[tasks[k].index];
    tests[k].label = tasks[k].label;
    tests[k].index = tasks[k].index;
    tests[k].source = t.source;
    tests[k].fold = -1;
    tests[k].warped = TestStream(cm, t, params, period, k, nullptr, &keypoint_tests[k]);
  });
  EvalResult result;
  result.calibration = cm->calibration;
  result.classifier = model.info().classifier;
  result.classes = model.num_classes();
  Tabulate(
      tests, params.fractions, result.classes, [&](const TestOutcome&) { return cm->calibration; },
      &result);
  for (const model::ClassModel& c : model.classes()) result.class_names.push_back(c.name);
  result.seed = model.info().seed;
  result.trajectories = static_cast<int>(tests.size());
  if (params.keypoints) {
    result.keypoint_fit = SummariseKeypointFits(keypoint_tests, *params.keypoints);
  }
  result.seconds = common::SecondsSince(start);
  return result;
}

EvalResult CombineSeeds(const std::vector<EvalResult>& runs) {
  if (runs.empty()) throw std::invalid_argument("CombineSeeds: no evaluations to combine");
  const EvalResult& first = runs.front();
  for (size_t i = 1; i < runs.size(); ++i) {
    const EvalResult& r = runs[i];
    if (r.rows.size() != first.rows.size() || r.trajectories != first.trajectories ||
        r.classes != first.classes) {
      throw std::invalid_argument(
          "CombineSeeds: evaluation " + std::to_string(i) + " has " +
          std::to_string(r.rows.size()) + " fractions, " + std::to_string(r.trajectories) +
          " trajectories and " + std::to_string(r.classes) + " classes, the first " +
          std::to_string(first.rows.size()) + ", " + std::to_string(first.trajectories) + " and " +
          std::to_string(first.classes));
    }
    for (size_t f = 0; f < r.rows.size(); ++f) {
      if (r.rows[f].ece_null.size() != first.rows[f].ece_null.size()) {
        throw std::invalid_argument("CombineSeeds: evaluation " + std::to_string(i) + " has " +
                                    std::to_string(r.rows[f].ece_null.size()) +
                                    " calibration draws at a fraction where the first has " +
                                    std::to_string(first.rows[f].ece_null.size()));
      }
      if (r.rows[f].fraction != first.rows[f].fraction) {
        throw std::invalid_argument("CombineSeeds: evaluation " + std::to_string(i) +
                                    " reports fraction " + std::to_string(r.rows[f].fraction) +
                                    " where the first reports " +
                                    std::to_string(first.rows[f].fraction));
      }
    }
  }
  EvalResult out = first;
  // Each run's outcomes are its own seed's (WriteOutcomesCsv takes the runs); a mean has none.
  if (runs.size() > 1) out.outcomes.clear();
  out.seconds = 0.0;
  for (const EvalResult& r : runs) out.seconds += r.seconds;
  const double n = static_cast<double>(runs.size());
  for (size_t f = 0; f < out.rows.size(); ++f) {
    FractionMetrics& m = out.rows[f];
    m = FractionMetrics{};
    m.fraction = first.rows[f].fraction;
    m.trajectories = first.rows[f].trajectories;
    m.seeds = 0;
    m.ece_null.assign(first.rows[f].ece_null.size(), 0.0);
    m.recognition_min = std::numeric_limits<double>::infinity();
    m.recognition_max = -std::numeric_limits<double>::infinity();
    for (const EvalResult& r : runs) {
      const FractionMetrics& x = r.rows[f];
      m.recognition += x.recognition / n;
      m.ece += x.ece / n;
      m.brier += x.brier / n;
      m.nll += x.nll / n;
      m.mean_confidence += x.mean_confidence / n;
      m.ece_floor += x.ece_floor / n;
      for (size_t d = 0; d < m.ece_null.size(); ++d) m.ece_null[d] += x.ece_null[d] / n;
      m.seeds += x.seeds;
      m.recognition_min = std::min(m.recognition_min, x.recognition_min);
      m.recognition_max = std::max(m.recognition_max, x.recognition_max);
    }
    double squares = 0.0;
    for (const EvalResult& r : runs) {
      squares += (r.rows[f].recognition - m.recognition) * (r.rows[f].recognition - m.recognition);
    }
    m.recognition_sd =
        runs.size() > 1 ? std::sqrt(squares / (n - 1.0)) : first.rows[f].recognition_sd;
    m.ece_p = ShareAtLeast(m.ece_null, m.ece);
  }
  return out;
}

WorstEceTest TestWorstEce(const EvalResult& result) {
  if (result.rows.empty()) throw std::invalid_argument("TestWorstEce: no rows");
  WorstEceTest t;
  const size_t draws = result.rows.front().ece_null.size();
  if (draws == 0) throw std::invalid_argument("TestWorstEce: the rows have no calibration draws");
  t.null.assign(draws, 0.0);
  t.worst_ece = -1.0;
  for (const FractionMetrics& m : result.rows) {
    if (m.ece_null.size() != draws) {
      throw std::invalid_argument(
          "TestWorstEce: the row at fraction " + std::to_string(m.fraction) + " has " +
          std::to_string(m.ece_null.size()) + " draws, the first " + std::to_string(draws));
    }
    if (m.ece > t.worst_ece) {
      t.worst_ece = m.ece;
      t.fraction = m.fraction;
    }
    for (size_t d = 0; d < draws; ++d) t.null[d] = std::max(t.null[d], m.ece_null[d]);
  }
  std::sort(t.null.begin(), t.null.end());
  t.p = ShareAtLeast(t.null, t.worst_ece);
  return t;
}

void WriteCsv(const EvalResult& result, std::ostream& out) {
  out << "fraction,recognition,ece,brier,nll,mean_confidence,trajectories,ece_floor,"
         "recognition_sd,recognition_min,recognition_max,seeds,ece_p\n";
  for (const FractionMetrics& r : result.rows) {
    out << std::fixed << std::setprecision(2) << r.fraction << std::setprecision(4) << ','
        << r.recognition << ',' << r.ece << ',' << r.brier << ',' << r.nll << ','
        << r.mean_confidence << ',' << r.trajectories << ',' << r.ece_floor << ','
        << r.recognition_sd << ',' << r.recognition_min << ',' << r.recognition_max << ','
        << r.seeds << ',' << r.ece_p << '\n';
  }
}

void WriteOutcomesCsv(const std::vector<EvalResult>& runs, std::ostream& out) {
  if (runs.empty()) throw std::invalid_argument("WriteOutcomesCsv: no evaluations");
  const EvalResult& first = runs.front();
  const auto fractions_of = [](const EvalResult& r) {
    std::vector<double> f;
    for (const FractionMetrics& m : r.rows) f.push_back(m.fraction);
    return f;
  };
  for (const EvalResult& r : runs) {
    if (r.class_names != first.class_names || fractions_of(r) != fractions_of(first)) {
      throw std::invalid_argument(
          "WriteOutcomesCsv: the evaluations have different classes or fractions");
    }
  }
  using common::CsvField;
  const std::vector<std::string>& names = first.class_names;
  out << "seed,class,trajectory,index,fraction,predicted,correct,confidence,p_true";
  for (const std::string& name : names) out << ',' << CsvField("p_" + name);
  out << ",fold,postures,progress";
  for (const std::string& name : names) out << ',' << CsvField("score_" + name);
  out << '\n';
  for (const EvalResult& r : runs) {
    for (const TrajectoryOutcome& o : r.outcomes) {
      const size_t f_count = r.rows.size();
      if (o.predicted.size() != f_count || o.posterior.size() != f_count ||
          o.scores.size() != f_count || o.postures.size() != f_count ||
          o.progress.size() != f_count || o.label < 0 ||
          o.label >= static_cast<int>(names.size())) {
        throw std::invalid_argument("WriteOutcomesCsv: the outcome of trajectory " +
                                    std::to_string(o.index) + " of class " +
                                    std::to_string(o.label) + " does not match its " +
                                    std::to_string(f_count) + " fractions and " +
                                    std::to_string(names.size()) + " classes");
      }
      const std::string trajectory =
          o.source.empty() ? "trajectory " + std::to_string(o.index) : o.source;
      for (size_t f = 0; f < r.rows.size(); ++f) {
        const Eigen::VectorXd& p = o.posterior[f];
        const int predicted = o.predicted[f];
        out << r.seed << ',' << CsvField(names[o.label]) << ',' << CsvField(trajectory) << ','
            << o.index << ',' << std::fixed << std::setprecision(2) << r.rows[f].fraction << ','
            << (predicted < 0 ? std::string("tie") : CsvField(names[predicted])) << ','
            << (predicted == o.label ? 1 : 0) << std::defaultfloat << std::setprecision(6) << ','
            << p.maxCoeff() << ',' << p(o.label);
        for (Eigen::Index c = 0; c < p.size(); ++c) out << ',' << p(c);
        out << ',' << o.fold << ',' << o.postures[f] << ',' << o.progress[f]
            << std::setprecision(10);
        for (Eigen::Index c = 0; c < o.scores[f].size(); ++c) out << ',' << o.scores[f](c);
        out << '\n';
      }
    }
  }
}

void WriteSvg(const EvalResult& result, const std::string& title,
              const std::vector<ReferenceCurve>& references, std::ostream& out) {
  constexpr double kW = 760, kH = 460, kL = 70, kR = 220, kT = 50, kB = 60;
  const double pw = kW - kL - kR, ph = kH - kT - kB;
  auto x = [&](double f) { return kL + f * pw; };
  auto y = [&](double v) { return kT + (1.0 - v) * ph; };
  const auto esc = [](const std::string& s) { return common::XmlEscape(s); };
  out << std::fixed << std::setprecision(1);
  out << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << kW << "\" height=\"" << kH
      << "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  out << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  out << "<text x=\"" << kL + pw / 2 << "\" y=\"28\" text-anchor=\"middle\" font-size=\"15\">"
      << esc(title) << "</text>\n";
  for (int i = 0; i <= 10; ++i) {
    const double v = i / 10.0;
    out << "<line x1=\"" << x(v) << "\" y1=\"" << y(0) << "\" x2=\"" << x(v) << "\" y2=\"" << y(1)
        << "\" stroke=\"#ddd\"/>\n";
    out << "<line x1=\"" << x(0) << "\" y1=\"" << y(v) << "\" x2=\"" << x(1) << "\" y2=\"" << y(v)
        << "\" stroke=\"#ddd\"/>\n";
    out << "<text x=\"" << x(v) << "\" y=\"" << y(0) + 18 << "\" text-anchor=\"middle\">"
        << static_cast<int>(std::lround(v * 100)) << "</text>\n";
    out << "<text x=\"" << x(0) - 8 << "\" y=\"" << y(v) + 4 << "\" text-anchor=\"end\">"
        << static_cast<int>(std::lround(v * 100)) << "</text>\n";
  }
  out << "<rect x=\"" << kL << "\" y=\"" << kT << "\" width=\"" << pw << "\" height=\"" << ph
      << "\" fill=\"none\" stroke=\"black\"/>\n";
  out << "<text x=\"" << kL + pw / 2 << "\" y=\"" << kH - 18
      << "\" text-anchor=\"middle\">observed fraction of the motion (%)</text>\n";
  out << "<text transform=\"translate(20," << kT + ph / 2
      << ") rotate(-90)\" text-anchor=\"middle\">recognition / ECE (%)</text>\n";
  auto polyline = [&](const std::vector<std::pair<double, double>>& pts, const std::string& color,
                      const std::string& dash) {
    out << "<polyline fill=\"none\" stroke=\"" << color << "\" stroke-width=\"2\""
        << (dash.empty() ? "" : " stroke-dasharray=\"" + dash + "\"") << " points=\"";
    for (const auto& [f, v] : pts) out << x(f) << ',' << y(std::clamp(v, 0.0, 1.0)) << ' ';
    out << "\"/>\n";
    for (const auto& [f, v] : pts) {
      out << "<circle cx=\"" << x(f) << "\" cy=\"" << y(std::clamp(v, 0.0, 1.0))
          << "\" r=\"2.5\" fill=\"" << color << "\"/>\n";
    }
  };
  std::vector<std::pair<double, double>> rec, ece;
  int seeds = 1;
  for (const FractionMetrics& r : result.rows) {
    rec.emplace_back(r.fraction, r.recognition);
    ece.emplace_back(r.fraction, r.ece);
    seeds = std::max(seeds, r.seeds);
  }
  if (seeds > 1) {
    // The seeds' spread: up along the highest recognition, back along the lowest.
    out << "<polygon fill=\"#1f77b4\" fill-opacity=\"0.18\" stroke=\"none\" points=\"";
    for (const FractionMetrics& r : result.rows) {
      out << x(r.fraction) << ',' << y(std::clamp(r.recognition_max, 0.0, 1.0)) << ' ';
    }
    for (auto r = result.rows.rbegin(); r != result.rows.rend(); ++r) {
      out << x(r->fraction) << ',' << y(std::clamp(r->recognition_min, 0.0, 1.0)) << ' ';
    }
    out << "\"/>\n";
  }
  // Where a perfectly calibrated predictor's ECE would fall (5 to 95% of the draws): the red
  // line above the band is miscalibration, inside it the test set's noise.
  const auto has_draws = [](const FractionMetrics& r) { return !r.ece_null.empty(); };
  const bool null_band =
      !result.rows.empty() && std::all_of(result.rows.begin(), result.rows.end(), has_draws);
  if (null_band) {
    const auto quantile = [](std::vector<double> v, double q) {
      std::sort(v.begin(), v.end());
      return v[static_cast<size_t>(std::lround(q * static_cast<double>(v.size() - 1)))];
    };
    out << "<polygon fill=\"#d62728\" fill-opacity=\"0.15\" stroke=\"none\" points=\"";
    for (const FractionMetrics& r : result.rows) {
      out << x(r.fraction) << ',' << y(std::clamp(quantile(r.ece_null, 0.95), 0.0, 1.0)) << ' ';
    }
    for (auto r = result.rows.rbegin(); r != result.rows.rend(); ++r) {
      out << x(r->fraction) << ',' << y(std::clamp(quantile(r->ece_null, 0.05), 0.0, 1.0)) << ' ';
    }
    out << "\"/>\n";
  }
  polyline(rec, "#1f77b4", "");
  polyline(ece, "#d62728", "5,3");
  const char* colors[] = {"#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"};
  int legend = 0;
  auto legend_entry = [&](const std::string& label, const std::string& color, bool marker_only) {
    const double ly = kT + 10 + 20 * legend++;
    if (marker_only) {
      out << "<rect x=\"" << kL + pw + 14 << "\" y=\"" << ly - 5
          << "\" width=\"10\" height=\"10\" fill=\"" << color << "\"/>\n";
    } else {
      out << "<line x1=\"" << kL + pw + 10 << "\" y1=\"" << ly << "\" x2=\"" << kL + pw + 30
          << "\" y2=\"" << ly << "\" stroke=\"" << color << "\" stroke-width=\"2\"/>\n";
    }
    out << "<text x=\"" << kL + pw + 36 << "\" y=\"" << ly + 4 << "\">" << esc(label)
        << "</text>\n";
  };
  legend_entry(
      seeds > 1 ? "recognition, mean of " + std::to_string(seeds) + " seeds" : "recognition",
      "#1f77b4", false);
  if (seeds > 1) legend_entry("lowest to highest seed", "#a8c8e4", true);
  legend_entry("ECE (10 bins)", "#d62728", false);
  if (null_band) legend_entry("ECE if calibrated, 5-95%", "#f3bebe", true);
  for (size_t r = 0; r < references.size(); ++r) {
    const std::string color = colors[r % 4];
    const ReferenceCurve& ref = references[r];
    for (size_t i = 0; i < ref.fractions.size() && i < ref.recognition.size(); ++i) {
      out << "<rect x=\"" << x(ref.fractions[i]) - 4 << "\" y=\"" << y(ref.recognition[i]) - 4
          << "\" width=\"8\" height=\"8\" fill=\"" << color << "\"/>\n";
    }
    legend_entry(ref.label, color, true);
  }
  out << "</svg>\n";
}

}  // namespace foresight::eval
