#include "core/eval/evaluation.h"

#include <Eigen/Cholesky>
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

#include "core/common/csv.h"
#include "core/common/demand.h"
#include "core/common/parallel_for.h"
#include "core/model/training.h"

namespace foresight::eval {
namespace {

using Clock = std::chrono::steady_clock;

// Raw scores of one stream at each reported fraction.
struct StreamScores {
  std::vector<Eigen::VectorXd> scores;  // per fraction, size C
  std::vector<int> distinct;            // per fraction
  std::vector<double> progress;         // per fraction, MotionClassifier::progress()
  // The calibration coordinate of fraction f under `key`.
  double Coordinate(size_t f, prediction::CalibrationKey key) const {
    return key == prediction::CalibrationKey::kProgress ? progress[f] : distinct[f];
  }
};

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
  if (!(p.time_warp > 0.0) || !std::isfinite(p.time_warp)) {
    throw std::invalid_argument("time warp must be a finite factor > 0, got " +
                                std::to_string(p.time_warp));
  }
  if (!(p.frame_period > 0.0)) {
    throw std::invalid_argument("frame period must be > 0 s, got " +
                                std::to_string(p.frame_period));
  }
  if (!(p.hand_weight >= 0.0) || !std::isfinite(p.hand_weight)) {
    throw std::invalid_argument("hand weight must be finite and >= 0, got " +
                                std::to_string(p.hand_weight));
  }
  if (p.hand_components < 1) {
    throw std::invalid_argument("hand components must be >= 1, got " +
                                std::to_string(p.hand_components));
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
  if (p.time_scale < 0.0) throw std::invalid_argument("time scale must be >= 0");
  if (p.fractions.empty()) throw std::invalid_argument("no observed fractions to report");
  if (!(p.outlier_weight >= 0.0 && p.outlier_weight < 1.0)) {
    throw std::invalid_argument("outlier weight must be in [0, 1), got " +
                                std::to_string(p.outlier_weight));
  }
  for (double f : p.fractions) {
    if (!(f > 0.0 && f <= 1.0)) {
      throw std::invalid_argument("observed fraction " + std::to_string(f) + " is outside (0, 1]");
    }
  }
}

// Streams `t` through a fresh classifier and records the scores at each fraction's prefix.
StreamScores Stream(const std::shared_ptr<const prediction::ClassifierModel>& model,
                    const motion::Trajectory& t, const std::vector<double>& fractions,
                    double frame_period) {
  prediction::MotionClassifier classifier(model);
  const int n = t.size();
  std::vector<int> prefix(fractions.size());
  for (size_t f = 0; f < fractions.size(); ++f) {
    prefix[f] = std::clamp(static_cast<int>(std::lround(fractions[f] * n)), 1, n);
  }
  StreamScores out;
  out.scores.resize(fractions.size());
  out.distinct.resize(fractions.size());
  out.progress.resize(fractions.size());
  for (int i = 0; i < n; ++i) {
    const double time_s = t.timed ? t.time(i) - t.time(0) : i * frame_period;
    classifier.Update(time_s, t.q.col(i));
    for (size_t f = 0; f < fractions.size(); ++f) {
      if (prefix[f] == i + 1) {
        out.scores[f] = classifier.scores();
        out.distinct[f] = classifier.distinct_postures();
        out.progress[f] = classifier.progress();
      }
    }
  }
  return out;
}

using common::ParallelFor;

std::vector<prediction::CalibrationSample> Samples(const std::vector<TestOutcome>& tests,
                                                   int exclude_fold,
                                                   prediction::CalibrationKey key) {
  std::vector<prediction::CalibrationSample> out;
  for (const TestOutcome& t : tests) {
    if (t.fold == exclude_fold) continue;
    for (size_t f = 0; f < t.plain.scores.size(); ++f) {
      out.push_back({t.plain.scores[f], t.plain.Coordinate(f, key), t.label});
    }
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

// Appends class `g`'s experts to `cm` (index per class = order of calls).
void AddExperts(const prediction::Gmm& g, prediction::ScorerKind scorer,
                const prediction::PhaseChainParams& chain,
                const prediction::SpeedMixtureParams& speed, double time_scale, double phase_end,
                prediction::ClassifierModel* cm) {
  if (scorer != prediction::ScorerKind::kSpeedMixture) {
    cm->chains.emplace_back(g, 0.0, phase_end, chain);
  }
  if (scorer != prediction::ScorerKind::kPhaseChain) {
    cm->mixtures.emplace_back(g, time_scale, phase_end, speed);
  }
}

// The outlier models of a classifier over the classes' joint GMMs: one pooled over all classes,
// or one per class (each pooled over that class's own GMM).
std::vector<prediction::OutlierModel> Outliers(const std::vector<const prediction::Gmm*>& joints,
                                               double weight, bool per_class) {
  if (!per_class) return {prediction::OutlierModel::Pooled(joints, weight)};
  std::vector<prediction::OutlierModel> out;
  for (const prediction::Gmm* g : joints)
    out.push_back(prediction::OutlierModel::Pooled({g}, weight));
  return out;
}

// The speed mixture of a hand expert: the posture experts' speed range, prior and floors with
// half their hypotheses. The hand's 3-D path varies slowly enough in phase that 7 hypotheses
// recognise as well as 13 (leave-one-out on rafi8 and iros8 within 0.2 points at every
// fraction) at half the cost.
prediction::SpeedMixture HandMixture(const prediction::Gmm& gmm,
                                     const prediction::SpeedMixtureParams& speed, double time_scale,
                                     double phase_end) {
  prediction::SpeedMixtureParams hs = speed;
  hs.hypotheses = (speed.hypotheses + 1) / 2;
  return prediction::SpeedMixture(gmm, time_scale, phase_end, hs);
}

// The hand-displacement companion over the classes' hand GMMs (`gmms`, class order): a
// HandMixture each, with the posture experts' outlier settings.
std::shared_ptr<const prediction::ClassifierModel> HandCompanion(
    const std::vector<const prediction::Gmm*>& gmms, const prediction::SpeedMixtureParams& speed,
    double time_scale, double phase_end, double outlier_weight, bool outlier_per_class,
    bool outlier_per_hypothesis) {
  auto companion = std::make_shared<prediction::ClassifierModel>();
  companion->features = prediction::FeatureKind::kHandDisplacement;
  for (const prediction::Gmm* g : gmms) {
    companion->mixtures.push_back(HandMixture(*g, speed, time_scale, phase_end));
  }
  if (outlier_weight > 0.0) {
    companion->outliers = Outliers(gmms, outlier_weight, outlier_per_class);
    companion->outlier_per_hypothesis = outlier_per_hypothesis;
  }
  return companion;
}

// The EM settings of the hand GMMs: the posture GMMs' with their own component count.
prediction::GmmFitParams HandFitParams(prediction::GmmFitParams p, int components) {
  p.components = components;
  return p;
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

// Responsibility-weighted moments of a GMM's components over columns of data: weight, sum x and
// sum x x^T per component.
struct Moments {
  Eigen::VectorXd s0;               // K
  Eigen::MatrixXd s1;               // D x K
  std::vector<Eigen::MatrixXd> s2;  // K of D x D
};

Moments ComponentMoments(const Eigen::Ref<const Eigen::MatrixXd>& resp,
                         const Eigen::Ref<const Eigen::MatrixXd>& data) {
  Moments m;
  m.s0 = resp.rowwise().sum();
  m.s1 = data * resp.transpose();
  for (Eigen::Index k = 0; k < resp.rows(); ++k) {
    const Eigen::MatrixXd weighted = data * resp.row(k).transpose().asDiagonal();
    m.s2.push_back(weighted * data.transpose());
  }
  return m;
}

// The GMM `full` (fitted on all of `all`'s columns) with the columns `held` removed by one
// M-step: each component moves by the change of its responsibility-weighted moments, so the
// covariance floor and any EM details of the full fit are kept. A component the held-out
// columns explain almost alone is kept as it is.
prediction::Gmm Downdate(const prediction::Gmm& full, const Moments& all, const Moments& held,
                         double all_count, double held_count) {
  const int K = full.components();
  const double rest_count = all_count - held_count;
  Eigen::VectorXd w(K);
  Eigen::MatrixXd mu = full.means();
  std::vector<Eigen::MatrixXd> cov = full.covariances();
  for (int k = 0; k < K; ++k) {
    const double n_all = all.s0(k), n_rest = all.s0(k) - held.s0(k);
    w(k) = full.weights()(k) + n_rest / rest_count - n_all / all_count;
    if (!(n_rest > 1e-3 * n_all) || !(n_rest > 1.0)) {
      w(k) = full.weights()(k);
      continue;
    }
    const Eigen::VectorXd m_all = all.s1.col(k) / n_all;
    const Eigen::VectorXd m_rest = (all.s1.col(k) - held.s1.col(k)) / n_rest;
    const Eigen::MatrixXd c_all = all.s2[k] / n_all - m_all * m_all.transpose();
    const Eigen::MatrixXd c_rest = (all.s2[k] - held.s2[k]) / n_rest - m_rest * m_rest.transpose();
    Eigen::MatrixXd c = cov[k] + (c_rest - c_all);
    c = 0.5 * (c + c.transpose());
    if (Eigen::LLT<Eigen::MatrixXd>(c).info() != Eigen::Success) continue;  // keep the full one
    mu.col(k) += m_rest - m_all;
    cov[k] = c;
  }
  w = w.cwiseMax(1e-12);
  w /= w.sum();
  return prediction::Gmm(w, mu, cov);
}

// Share of `draws` at least `observed`; NaN for no draws. A relative tolerance keeps a draw that
// equals the observed value up to rounding (its ECE summed in another order) counted.
double ShareAtLeast(const std::vector<double>& draws, double observed) {
  if (draws.empty()) return std::numeric_limits<double>::quiet_NaN();
  const double bar = observed - 1e-12 * std::max(1.0, std::abs(observed));
  const auto n = std::count_if(draws.begin(), draws.end(), [&](double d) { return d >= bar; });
  return static_cast<double>(n) / static_cast<double>(draws.size());
}

}  // namespace

std::vector<double> DefaultFractions() {
  std::vector<double> f;
  for (int i = 1; i <= 20; ++i) f.push_back(0.05 * i);
  return f;
}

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
  const int spt = params.samples_per_trajectory;
  const double ts =
      params.time_scale > 0.0 ? params.time_scale : model::AutomaticTimeScale(library, spt);
  EvalResult result;
  result.time_scale = ts;
  result.classes = classes;
  const model::ClassifierSettings measured =
      model::MeasureClassifierSettings(library, spt, params.frame_period);
  result.chain = params.chain;
  if (!(result.chain.nominal_postures > 0.0)) {
    result.chain.nominal_postures = measured.chain.nominal_postures;
  }
  result.scorer = params.scorer;
  result.speed = params.speed;
  if (!(result.speed.index_rate > 0.0)) result.speed.index_rate = measured.speed.index_rate;
  result.relative_dofs = params.relative_dofs;
  result.progress_step = measured.progress_step;
  result.outlier_weight = params.outlier_weight;
  result.outlier_per_class = params.outlier_per_class;
  result.outlier_per_hypothesis = params.outlier_per_hypothesis;
  result.hand_weight = params.hand_weight;
  const double phase_end = ts * (spt - 1);

  // Full-library fit of every class (the other classes' models in every fold).
  std::vector<std::shared_ptr<const prediction::Gmm>> full(classes);
  ParallelFor(classes, params.threads, nullptr, [&](int c) {
    const Eigen::MatrixXd data =
        model::ClassTrainingData(library.classes[c], spt, ts, params.relative_dofs);
    const prediction::UniqueColumns u = prediction::DeduplicateColumns(data);
    full[c] = std::make_shared<const prediction::Gmm>(
        prediction::FitGmm(u.data, u.counts, params.gmm).gmm);
  });
  prediction::ClassifierModel full_model;
  full_model.relative_dofs = params.relative_dofs;
  full_model.progress_step = result.progress_step;
  for (int c = 0; c < classes; ++c) {
    AddExperts(*full[c], result.scorer, result.chain, result.speed, ts, phase_end, &full_model);
  }
  // The hand-displacement companion, fitted the same way.
  const bool hand = params.hand_weight > 0.0;
  std::vector<std::shared_ptr<const prediction::Gmm>> full_hand(hand ? classes : 0);
  ParallelFor(static_cast<int>(full_hand.size()), params.threads, nullptr, [&](int c) {
    const prediction::UniqueColumns u =
        prediction::DeduplicateColumns(model::HandTrainingData(library.classes[c], spt, ts));
    const prediction::GmmFitParams fit = HandFitParams(params.gmm, params.hand_components);
    full_hand[c] =
        std::make_shared<const prediction::Gmm>(prediction::FitGmm(u.data, u.counts, fit).gmm);
  });
  // The companion of a fold whose held-out class `label` has the refitted hand GMM `refit`
  // (label -1: every class's full fit).
  auto hand_companion = [&](int label, const prediction::Gmm* refit) {
    std::vector<const prediction::Gmm*> gmms;
    for (int c = 0; c < classes; ++c) gmms.push_back(c == label ? refit : full_hand[c].get());
    return HandCompanion(gmms, result.speed, ts, phase_end, params.outlier_weight,
                         params.outlier_per_class, params.outlier_per_hypothesis);
  };
  if (hand) {
    full_model.companion = hand_companion(-1, nullptr);
    full_model.companion_weight = params.hand_weight;
  }

  const std::vector<Task> tasks = EveryTrajectory(library);
  std::vector<TestOutcome> tests(tasks.size());
  ParallelFor(static_cast<int>(tasks.size()), params.threads, progress, [&](int k) {
    const Task& task = tasks[k];
    const motion::MotionClass& cls = library.classes[task.label];
    motion::MotionClass rest;
    rest.name = cls.name;
    for (int i = 0; i < static_cast<int>(cls.trajectories.size()); ++i) {
      if (i != task.index) rest.trajectories.push_back(cls.trajectories[i]);
    }
    const Eigen::MatrixXd data = model::ClassTrainingData(rest, spt, ts, params.relative_dofs);
    const prediction::UniqueColumns u = prediction::DeduplicateColumns(data);
    const prediction::Gmm refit =
        prediction::RefineGmm(*full[task.label], u.data, u.counts, params.gmm).gmm;
    auto cm = std::make_shared<prediction::ClassifierModel>(full_model);
    prediction::ClassifierModel own;
    AddExperts(refit, result.scorer, result.chain, result.speed, ts, phase_end, &own);
    if (!own.chains.empty()) cm->chains[task.label] = own.chains.front();
    if (!own.mixtures.empty()) cm->mixtures[task.label] = own.mixtures.front();
    if (params.outlier_weight > 0.0) {
      std::vector<const prediction::Gmm*> joints;
      for (int c = 0; c < classes; ++c) joints.push_back(c == task.label ? &refit : full[c].get());
      cm->outliers = Outliers(joints, params.outlier_weight, params.outlier_per_class);
      cm->outlier_per_hypothesis = params.outlier_per_hypothesis;
    }
    if (hand) {
      const prediction::UniqueColumns uh =
          prediction::DeduplicateColumns(model::HandTrainingData(rest, spt, ts));
      const prediction::Gmm hand_refit =
          prediction::RefineGmm(*full_hand[task.label], uh.data, uh.counts, params.gmm).gmm;
      cm->companion = hand_companion(task.label, &hand_refit);
    }
    const motion::Trajectory& test = cls.trajectories[task.index];
    TestOutcome& out = tests[k];
    out.label = task.label;
    out.index = task.index;
    out.source = test.source;
    out.fold = task.index % params.calibration_folds;
    out.plain = Stream(cm, test, params.fractions, params.frame_period);
    out.warped = params.time_warp == 1.0 ? out.plain
                                         : Stream(cm, TimeWarp(test, params.time_warp),
                                                  params.fractions, params.frame_period);
  });

  // Cross-fitted calibration: each test's posterior uses parameters fitted without its fold.
  std::vector<prediction::Calibration> fold_calibration(params.calibration_folds);
  for (int f = 0; f < params.calibration_folds; ++f) {
    fold_calibration[f] = prediction::FitCalibration(
        Samples(tests, f, params.calibration_key), params.calibration_knots, params.calibration_key,
        params.calibration_loss);
  }
  result.calibration = prediction::FitCalibration(Samples(tests, -1, params.calibration_key),
                                                  params.calibration_knots, params.calibration_key,
                                                  params.calibration_loss);
  Tabulate(
      tests, params.fractions, classes,
      [&](const TestOutcome& t) { return fold_calibration[t.fold]; }, &result);
  for (const motion::MotionClass& c : library.classes) result.class_names.push_back(c.name);
  result.seed = params.gmm.seed;
  result.trajectories = static_cast<int>(tests.size());
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return result;
}

std::shared_ptr<const prediction::ClassifierModel> ClassifierFromModel(
    const model::MotionModel& model) {
  const model::ModelInfo& info = model.info();
  const model::ClassifierSettings settings = info.classifier.value_or(model::ClassifierSettings{});
  auto cm = std::make_shared<prediction::ClassifierModel>();
  for (const model::ClassModel& c : model.classes()) {
    // A classifier GMM has its own phase feature scale; the GMR GMM has the model's.
    const bool own = c.classifier_gmm != nullptr;
    const double ts = own && settings.time_scale > 0.0 ? settings.time_scale : info.time_scale;
    AddExperts(own ? *c.classifier_gmm : *c.gmm, settings.scorer, settings.chain, settings.speed,
               ts, ts * (info.samples_per_trajectory - 1), cm.get());
  }
  cm->calibration = settings.calibration;
  cm->progress_step = settings.progress_step;
  if (settings.outlier_weight > 0.0) {
    std::vector<const prediction::Gmm*> joints;
    for (const model::ClassModel& c : model.classes()) {
      joints.push_back(c.classifier_gmm ? c.classifier_gmm.get() : c.gmm.get());
    }
    cm->outliers = Outliers(joints, settings.outlier_weight, settings.outlier_per_class);
    cm->outlier_per_hypothesis = settings.outlier_per_hypothesis;
  }
  // Relative features only with GMMs fitted on them.
  if (!model.classes().front().classifier_gmm && !settings.relative_dofs.empty()) {
    throw std::invalid_argument("ClassifierFromModel: relative DoF without classifier GMMs");
  }
  cm->relative_dofs = settings.relative_dofs;
  if (info.classifier && settings.hand_weight > 0.0) {
    // MotionModel guarantees a hand GMM in every class; it shares the classifier GMM's phase.
    std::vector<const prediction::Gmm*> gmms;
    for (const model::ClassModel& c : model.classes()) gmms.push_back(c.hand_gmm.get());
    const double ts = settings.time_scale > 0.0 ? settings.time_scale : info.time_scale;
    cm->companion = HandCompanion(gmms, settings.speed, ts, ts * (info.samples_per_trajectory - 1),
                                  settings.outlier_weight, settings.outlier_per_class,
                                  settings.outlier_per_hypothesis);
    cm->companion_weight = settings.hand_weight;
  }
  return cm;
}

model::ClassifierSettings CalibrateClassifier(const model::MotionModel& model,
                                              const motion::MotionLibrary& library,
                                              const EvalParams& params) {
  CheckParams(params);
  const int classes = model.num_classes();
  if (static_cast<int>(library.classes.size()) != classes) {
    throw std::invalid_argument("the model has " + std::to_string(classes) +
                                " classes, the library " + std::to_string(library.classes.size()));
  }
  if (!model.info().classifier) {
    throw std::invalid_argument("CalibrateClassifier: the model holds no classifier settings");
  }
  for (const motion::MotionClass& c : library.classes) {
    if (c.trajectories.size() < 2) {
      throw std::invalid_argument("calibration needs >= 2 trajectories per class; class '" +
                                  c.name + "' has " + std::to_string(c.trajectories.size()));
    }
  }
  model::ClassifierSettings settings = *model.info().classifier;
  const std::shared_ptr<const prediction::ClassifierModel> full = ClassifierFromModel(model);
  const int spt = model.info().samples_per_trajectory;
  const bool own = model.classes().front().classifier_gmm != nullptr;
  const double ts =
      own && settings.time_scale > 0.0 ? settings.time_scale : model.info().time_scale;
  const std::vector<int> relative = own ? settings.relative_dofs : std::vector<int>{};

  // A class GMM with the data it was fitted on and its responsibilities there: what removing one
  // trajectory's moments from it needs.
  struct ClassData {
    const prediction::Gmm* gmm = nullptr;
    Eigen::MatrixXd data;
    Eigen::MatrixXd resp;
    Moments all;

    void Prepare(const prediction::Gmm& g, Eigen::MatrixXd d) {
      gmm = &g;
      data = std::move(d);
      resp = g.ComponentLogDensities(data);
      for (Eigen::Index n = 0; n < resp.cols(); ++n) {
        const double top = resp.col(n).maxCoeff();
        resp.col(n) = (resp.col(n).array() - top).exp().matrix();
        resp.col(n) /= resp.col(n).sum();
      }
      all = ComponentMoments(resp, data);
    }
    // The GMM without trajectory `index` (spt columns from index * spt).
    prediction::Gmm WithoutTrajectory(int index, int spt) const {
      const Eigen::Index begin = static_cast<Eigen::Index>(index) * spt;
      const Moments held =
          ComponentMoments(resp.middleCols(begin, spt), data.middleCols(begin, spt));
      return Downdate(*gmm, all, held, static_cast<double>(data.cols()), static_cast<double>(spt));
    }
  };
  const bool hand = full->companion != nullptr;
  std::vector<ClassData> per_class(classes), per_class_hand(hand ? classes : 0);
  ParallelFor(classes, params.threads, nullptr, [&](int c) {
    const model::ClassModel& cls = model.classes()[c];
    per_class[c].Prepare(own ? *cls.classifier_gmm : *cls.gmm,
                         model::ClassTrainingData(library.classes[c], spt, ts, relative));
    if (hand) {
      per_class_hand[c].Prepare(*cls.hand_gmm,
                                model::HandTrainingData(library.classes[c], spt, ts));
    }
  });

  const std::vector<Task> tasks = EveryTrajectory(library);
  std::vector<TestOutcome> tests(tasks.size());
  ParallelFor(static_cast<int>(tasks.size()), params.threads, nullptr, [&](int k) {
    const Task& task = tasks[k];
    const prediction::Gmm loo = per_class[task.label].WithoutTrajectory(task.index, spt);
    auto cm = std::make_shared<prediction::ClassifierModel>(*full);
    prediction::ClassifierModel mine;
    AddExperts(loo, settings.scorer, settings.chain, settings.speed, ts, ts * (spt - 1), &mine);
    if (!mine.chains.empty()) cm->chains[task.label] = mine.chains.front();
    if (!mine.mixtures.empty()) cm->mixtures[task.label] = mine.mixtures.front();
    if (hand) {
      // As for the posture experts: the held-out class's expert refitted, the outliers kept.
      auto companion = std::make_shared<prediction::ClassifierModel>(*full->companion);
      companion->mixtures[task.label] =
          HandMixture(per_class_hand[task.label].WithoutTrajectory(task.index, spt), settings.speed,
                      ts, ts * (spt - 1));
      cm->companion = std::move(companion);
    }
    tests[k].label = task.label;
    tests[k].plain = Stream(cm, library.classes[task.label].trajectories[task.index],
                            params.fractions, params.frame_period);
  });
  // A bundle from before the progress step can only be keyed on distinct postures.
  const prediction::CalibrationKey key = settings.progress_step > 0.0
                                             ? params.calibration_key
                                             : prediction::CalibrationKey::kDistinctPostures;
  settings.calibration = prediction::FitCalibration(
      Samples(tests, -1, key), params.calibration_knots, key, params.calibration_loss);
  return settings;
}

EvalResult RunHoldout(const model::MotionModel& model, const motion::MotionLibrary& library,
                      const EvalParams& params, const EvalProgress& progress) {
  CheckParams(params);
  const Clock::time_point start = Clock::now();
  if (static_cast<int>(library.classes.size()) != model.num_classes()) {
    throw std::invalid_argument("the model has " + std::to_string(model.num_classes()) +
                                " classes, the library " + std::to_string(library.classes.size()));
  }
  const std::shared_ptr<const prediction::ClassifierModel> cm = ClassifierFromModel(model);
  const std::vector<Task> tasks = EveryTrajectory(library);
  if (tasks.empty()) throw std::invalid_argument("the library holds no trajectories");
  std::vector<TestOutcome> tests(tasks.size());
  ParallelFor(static_cast<int>(tasks.size()), params.threads, progress, [&](int k) {
    const motion::Trajectory& t = library.classes[tasks[k].label].trajectories[tasks[k].index];
    tests[k].label = tasks[k].label;
    tests[k].index = tasks[k].index;
    tests[k].source = t.source;
    tests[k].fold = -1;
    tests[k].warped =
        Stream(cm, TimeWarp(t, params.time_warp), params.fractions, params.frame_period);
  });
  EvalResult result;
  result.calibration = cm->calibration;
  const model::ClassifierSettings settings =
      model.info().classifier.value_or(model::ClassifierSettings{});
  result.chain = settings.chain;
  result.scorer = settings.scorer;
  result.speed = settings.speed;
  result.relative_dofs = cm->relative_dofs;
  result.progress_step = cm->progress_step;
  result.outlier_weight = settings.outlier_weight;
  result.outlier_per_class = settings.outlier_per_class;
  result.outlier_per_hypothesis = settings.outlier_per_hypothesis;
  result.hand_weight = cm->companion ? cm->companion_weight : 0.0;
  result.time_scale = model.info().time_scale;
  result.classes = model.num_classes();
  Tabulate(
      tests, params.fractions, result.classes, [&](const TestOutcome&) { return cm->calibration; },
      &result);
  for (const model::ClassModel& c : model.classes()) result.class_names.push_back(c.name);
  result.seed = model.info().seed;
  result.trajectories = static_cast<int>(tests.size());
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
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
  auto esc = [](const std::string& s) {
    std::string o;
    for (char ch : s) {
      if (ch == '<')
        o += "&lt;";
      else if (ch == '>')
        o += "&gt;";
      else if (ch == '&')
        o += "&amp;";
      else
        o += ch;
    }
    return o;
  };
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
