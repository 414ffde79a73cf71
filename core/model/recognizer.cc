#include "core/model/recognizer.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/common/parallel_for.h"
#include "core/model/training.h"

namespace foresight::model {
namespace {

// The speed mixture of one class's hand expert: the posture experts' speed range, prior and
// floors with half their hypotheses.
prediction::SpeedMixture HandMixture(const prediction::Gmm& gmm, const ClassifierConfig& config,
                                     double time_scale, double phase_end) {
  prediction::SpeedMixtureParams hs = config.speed;
  hs.hypotheses = (config.speed.hypotheses + 1) / 2;
  return prediction::SpeedMixture(gmm, time_scale, phase_end, hs);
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

// A class GMM with the data it was fitted on and its responsibilities there: what removing one
// trajectory's moments from it needs.
class DowndatableGmm {
 public:
  void Prepare(const prediction::Gmm& g, Eigen::MatrixXd d) {
    gmm_ = &g;
    data_ = std::move(d);
    resp_ = g.ComponentLogDensities(data_);
    for (Eigen::Index n = 0; n < resp_.cols(); ++n) {
      const double top = resp_.col(n).maxCoeff();
      resp_.col(n) = (resp_.col(n).array() - top).exp().matrix();
      resp_.col(n) /= resp_.col(n).sum();
    }
    all_ = ComponentMoments(resp_, data_);
  }

  // The GMM without trajectory `index` (spt columns from index * spt).
  [[nodiscard]] prediction::Gmm WithoutTrajectory(int index, int spt) const {
    const Eigen::Index begin = static_cast<Eigen::Index>(index) * spt;
    const Moments held =
        ComponentMoments(resp_.middleCols(begin, spt), data_.middleCols(begin, spt));
    return Downdate(*gmm_, all_, held, static_cast<double>(data_.cols()), static_cast<double>(spt));
  }

 private:
  const prediction::Gmm* gmm_ = nullptr;
  Eigen::MatrixXd data_;
  Eigen::MatrixXd resp_;
  Moments all_;
};

void CheckCalibrationLibrary(const MotionModel& model, const motion::MotionLibrary& library) {
  if (static_cast<int>(library.classes.size()) != model.num_classes()) {
    throw std::invalid_argument("the model has " + std::to_string(model.num_classes()) +
                                " classes, the library " + std::to_string(library.classes.size()));
  }
  for (const motion::MotionClass& c : library.classes) {
    if (c.trajectories.size() < 2) {
      throw std::invalid_argument("calibration needs >= 2 trajectories per class; class '" +
                                  c.name + "' has " + std::to_string(c.trajectories.size()));
    }
  }
}

}  // namespace

std::vector<double> DefaultFractions() {
  std::vector<double> f;
  for (int i = 1; i <= 20; ++i) f.push_back(0.05 * i);
  return f;
}

prediction::GmmFitParams ClassifierFitParams(prediction::GmmFitParams gmm,
                                             const ClassifierConfig& config) {
  gmm.covariance_floor = config.covariance_floor;
  return gmm;
}

prediction::GmmFitParams HandFitParams(const prediction::GmmFitParams& gmm,
                                       const ClassifierConfig& config) {
  prediction::GmmFitParams p = ClassifierFitParams(gmm, config);
  p.components = config.hand_components;
  return p;
}

void AddExperts(const prediction::Gmm& g, const ClassifierConfig& config, double time_scale,
                double phase_end, prediction::ClassifierModel* cm) {
  if (config.scorer != prediction::ScorerKind::kSpeedMixture) {
    cm->chains.emplace_back(g, 0.0, phase_end, config.chain);
  }
  if (config.scorer != prediction::ScorerKind::kPhaseChain) {
    cm->mixtures.emplace_back(g, time_scale, phase_end, config.speed);
  }
}

std::vector<prediction::OutlierModel> OutlierModels(
    const std::vector<const prediction::Gmm*>& joints, const ClassifierConfig& config) {
  if (!(config.outlier_weight > 0.0)) return {};
  if (!config.outlier_per_class) {
    return {prediction::OutlierModel::Pooled(joints, config.outlier_weight)};
  }
  std::vector<prediction::OutlierModel> out;
  out.reserve(joints.size());
  for (const prediction::Gmm* g : joints) {
    out.push_back(prediction::OutlierModel::Pooled({g}, config.outlier_weight));
  }
  return out;
}

std::shared_ptr<const prediction::ClassifierModel> HandCompanion(
    const std::vector<const prediction::Gmm*>& gmms, const ClassifierConfig& config,
    double time_scale, double phase_end) {
  prediction::ClassifierModel companion;
  companion.features = prediction::FeatureKind::kHandDisplacement;
  for (const prediction::Gmm* g : gmms) {
    companion.mixtures.push_back(HandMixture(*g, config, time_scale, phase_end));
  }
  if (config.outlier_weight > 0.0) {
    companion.outliers = OutlierModels(gmms, config);
    companion.outlier_per_hypothesis = config.outlier_per_hypothesis;
  }
  return prediction::CheckedClassifierModel(std::move(companion));
}

std::shared_ptr<const prediction::ClassifierModel> ClassifierFromModel(const MotionModel& model) {
  const ModelInfo& info = model.info();
  const ClassifierConfig& config = info.classifier;
  const double ts = config.time_scale;
  const double phase_end = ts * (info.samples_per_trajectory - 1);
  prediction::ClassifierModel cm;
  std::vector<const prediction::Gmm*> joints, hands;
  for (const ClassModel& c : model.classes()) {
    AddExperts(*c.classifier_gmm, config, ts, phase_end, &cm);
    joints.push_back(c.classifier_gmm.get());
    hands.push_back(c.hand_gmm.get());
  }
  cm.calibration = info.calibration;
  cm.progress_step = config.progress_step;
  cm.relative_dofs = config.relative_dofs;
  if (config.outlier_weight > 0.0) {
    cm.outliers = OutlierModels(joints, config);
    cm.outlier_per_hypothesis = config.outlier_per_hypothesis;
  }
  if (config.hand_weight > 0.0) {
    // MotionModel guarantees a hand GMM in every class; it shares the classifier GMM's phase.
    cm.companion = HandCompanion(hands, config, ts, phase_end);
    cm.companion_weight = config.hand_weight;
  }
  return prediction::CheckedClassifierModel(std::move(cm));
}

StreamScores StreamPrefixes(const std::shared_ptr<const prediction::ClassifierModel>& model,
                            const motion::Trajectory& t, const std::vector<double>& fractions,
                            double frame_period, const std::vector<bool>* accepted) {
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
    if (accepted == nullptr || (*accepted)[static_cast<size_t>(i)]) {
      classifier.Update(time_s, t.q.col(i));
    }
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

void AppendCalibrationSamples(const StreamScores& stream, int label, prediction::CalibrationKey key,
                              std::vector<prediction::CalibrationSample>* samples) {
  for (size_t f = 0; f < stream.scores.size(); ++f) {
    samples->push_back({stream.scores[f], stream.Coordinate(f, key), label});
  }
}

prediction::Calibration CalibrateClassifier(const MotionModel& model,
                                            const motion::MotionLibrary& library, int threads) {
  if (threads < 1) {
    throw std::invalid_argument("calibration threads must be >= 1, got " + std::to_string(threads));
  }
  CheckCalibrationLibrary(model, library);
  const int classes = model.num_classes();
  const ClassifierConfig& config = model.info().classifier;
  const std::shared_ptr<const prediction::ClassifierModel> full = ClassifierFromModel(model);
  const int spt = model.info().samples_per_trajectory;
  const double ts = config.time_scale;
  const double phase_end = ts * (spt - 1);

  const bool hand = full->companion != nullptr;
  std::vector<DowndatableGmm> per_class(classes), per_class_hand(hand ? classes : 0);
  common::ParallelFor(classes, threads, nullptr, [&](int c) {
    const ClassModel& cls = model.classes()[c];
    per_class[c].Prepare(*cls.classifier_gmm,
                         ClassTrainingData(library.classes[c], spt, ts, config.relative_dofs));
    if (hand)
      per_class_hand[c].Prepare(*cls.hand_gmm, HandTrainingData(library.classes[c], spt, ts));
  });

  struct Held {
    int label;
    int index;
  };
  std::vector<Held> tasks;
  for (int c = 0; c < classes; ++c) {
    for (int i = 0; i < static_cast<int>(library.classes[c].trajectories.size()); ++i) {
      tasks.push_back({c, i});
    }
  }
  const std::vector<double> fractions = DefaultFractions();
  std::vector<StreamScores> streams(tasks.size());
  common::ParallelFor(static_cast<int>(tasks.size()), threads, nullptr, [&](int k) {
    const Held& task = tasks[k];
    const prediction::Gmm loo = per_class[task.label].WithoutTrajectory(task.index, spt);
    auto cm = std::make_shared<prediction::ClassifierModel>(*full);
    prediction::ClassifierModel mine;
    AddExperts(loo, config, ts, phase_end, &mine);
    if (!mine.chains.empty()) cm->chains[task.label] = mine.chains.front();
    if (!mine.mixtures.empty()) cm->mixtures[task.label] = mine.mixtures.front();
    if (hand) {
      // As for the posture experts: the held-out class's expert refitted, the outliers kept.
      auto companion = std::make_shared<prediction::ClassifierModel>(*full->companion);
      companion->mixtures[task.label] = HandMixture(
          per_class_hand[task.label].WithoutTrajectory(task.index, spt), config, ts, phase_end);
      cm->companion = std::move(companion);
    }
    streams[k] = StreamPrefixes(cm, library.classes[task.label].trajectories[task.index], fractions,
                                config.frame_period);
  });
  // Without a progress step (a library whose motions never leave their first posture) the
  // calibration can only be keyed on distinct postures.
  const prediction::CalibrationKey key = config.progress_step > 0.0
                                             ? config.calibration_key
                                             : prediction::CalibrationKey::kDistinctPostures;
  std::vector<prediction::CalibrationSample> samples;
  for (size_t k = 0; k < tasks.size(); ++k) {
    AppendCalibrationSamples(streams[k], tasks[k].label, key, &samples);
  }
  return prediction::FitCalibration(samples, config.calibration_knots, key,
                                    config.calibration_loss);
}

}  // namespace foresight::model
