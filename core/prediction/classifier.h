#pragma once

#include <Eigen/Core>
#include <limits>
#include <memory>
#include <vector>

#include "core/prediction/calibration.h"
#include "core/prediction/gmm.h"

namespace foresight::prediction {

// How a class's phase chain is built and scored. See PhaseChain.
struct PhaseChainParams {
  // Phase states J per class, evenly spaced over the training phase range, >= 2.
  int states = 25;
  // Added to the diagonal of every state's covariance, squared DoF units (rad^2, m^2), > 0.
  double covariance_floor = 1e-4;
  // Expected distinct postures of a motion at the training speed, > 0: sets the nominal phase
  // advance per posture r = (states - 1) / nominal_postures. The transition law absorbs speeds
  // from about 0.4x to 2.5x of it.
  double nominal_postures = 75.0;
};

// One class's left-to-right chain of J phase states. State j emits postures from the GMR
// conditional Gaussian of the class's joint [phase, q] GMM at phase_j (law-of-total-covariance
// covariance plus the floor). The chain starts in state 0; per posture the phase stays, advances
// by 1 or by 2 (probabilities 1 - 0.85 r, 0.7 r, 0.15 r for the nominal advance r, clamped);
// the last state absorbs. Immutable.
class PhaseChain {
 public:
  // joint: GMM over [phase feature, q] (dimension 1 + dof, phase first). phase_begin/phase_end:
  // the phase feature's range over a training motion (e.g. 0 and 99 * time_scale).
  // Throws std::invalid_argument for a joint of dimension < 2, phase_end <= phase_begin,
  // non-finite inputs or invalid params.
  PhaseChain(const Gmm& joint, double phase_begin, double phase_end,
             const PhaseChainParams& params);

  // Directly from per-state means (dof x J) and covariances (J of dof x dof, SPD; the floor is
  // NOT added). Throws std::invalid_argument for bad shapes or a non-SPD covariance.
  PhaseChain(const Eigen::Ref<const Eigen::MatrixXd>& means,
             const std::vector<Eigen::MatrixXd>& covariances, const PhaseChainParams& params);

  int states() const { return static_cast<int>(means_.cols()); }
  int dof() const { return static_cast<int>(means_.rows()); }
  // State means, dof x J.
  const Eigen::MatrixXd& means() const { return means_; }
  // log of stay / advance-1 / advance-2 transition probabilities.
  const Eigen::Vector3d& log_transitions() const { return log_transitions_; }

  // log N(q | state j) for every state into out (size J). q has size dof(); not checked.
  void EmissionLogDensities(const Eigen::Ref<const Eigen::VectorXd>& q,
                            Eigen::Ref<Eigen::VectorXd> out) const;

 private:
  void Build(const std::vector<Eigen::MatrixXd>& covariances, const PhaseChainParams& params);

  Eigen::MatrixXd means_;          // dof x J
  Eigen::MatrixXd whiten_;         // (J * dof) x dof: stacked L_j^-1
  Eigen::VectorXd whiten_offset_;  // J * dof: stacked L_j^-1 mu_j
  Eigen::VectorXd log_norm_;       // J
  Eigen::Vector3d log_transitions_;
};

// How a class's speed mixture is built and scored. See SpeedMixture.
struct SpeedMixtureParams {
  // Speed hypotheses s_k, log-spaced over [min_speed, max_speed], >= 1 (1: the single speed
  // sqrt(min_speed * max_speed)); fine enough that a motion's own speed lies near one
  // (docs/results.md, "Speed hypotheses").
  int hypotheses = 13;
  // Slowest and fastest speed relative to the nominal one, 0 < min_speed <= max_speed.
  double min_speed = 0.7;
  double max_speed = 1.43;
  // Training sample index advanced per second at the nominal speed, 1/s, > 0: (samples per
  // training trajectory - 1) / mean training motion duration. 30 = one resampled sample per
  // frame of a 30 Hz recording of the nominal length (the compound libraries).
  double index_rate = 30.0;
  // Added to the diagonal of every component's conditional q covariance, squared DoF units, >= 0.
  double covariance_floor = 1e-4;
  // Prior over the hypotheses: log-normal in the speed with this standard deviation of
  // log(speed) around 1x, >= 0; 0 = uniform over the grid. 0.1: human movement durations vary by
  // about 10% (docs/results.md, "Speed prior").
  double prior_log_sd = 0.1;
  // A hypothesis whose running log-likelihood falls this far below the class's best is dropped
  // for the rest of the motion, nats, > 0.
  double prune_nats = 30.0;
  // Whiten postures with the AVX2 + FMA kernel when the CPU has both (picked at run time; the
  // binary still runs on any x86-64). False forces the portable kernel. Both give the same
  // densities up to rounding; the AVX2 one takes about half the time.
  bool cpu_dispatch = true;
};

// One class's joint [phase, q] GMM scored at the phase a speed hypothesis assigns to a posture:
// for hypothesis k the posture seen `elapsed` seconds after the first one is at training phase
// t_k = clamp(s_k * index_rate * phase_per_index * elapsed, 0, phase_end), and its density is
// p(t_k, q) = sum_m w_m N(t_k | m) N(q | mu_q|t,m(t_k), Sigma_q|t,m + floor I) (the joint density
// factored through each component's conditional). Precomputes every component's whitening
// L_m^-1 (lower triangular) so that one posture costs K dof (dof + 1) / 2 multiply-adds,
// vectorised across the components, plus O(K) per live hypothesis. Immutable.
class SpeedMixture {
 public:
  // joint: GMM over [phase feature, q] (phase first, dimension 1 + dof); phase_per_index: phase
  // feature units per training sample index (the training time scale), > 0; phase_end: the phase
  // feature of the last training sample, > 0. Throws std::invalid_argument for a joint of
  // dimension < 2, non-positive or non-finite phase_per_index / phase_end, or invalid params.
  SpeedMixture(const Gmm& joint, double phase_per_index, double phase_end,
               const SpeedMixtureParams& params);

  int dof() const { return dof_; }
  int components() const { return static_cast<int>(mu_t_.size()); }
  int hypotheses() const { return static_cast<int>(phase_rates_.size()); }
  // Phase feature units per second of each hypothesis, size hypotheses(), increasing.
  const Eigen::VectorXd& phase_rates() const { return phase_rates_; }
  double phase_end() const { return phase_end_; }
  double log_phase_end() const { return log_phase_end_; }
  // Hypotheses this far (nats) below the best are dropped.
  double prune_nats() const { return prune_nats_; }
  // True when LogDensities runs the AVX2 + FMA whitening kernel.
  bool uses_avx2() const { return avx2_; }
  // log prior of each hypothesis, size hypotheses(), log-sum-exp 0.
  const Eigen::VectorXd& log_prior() const { return log_prior_; }
  // Phase of hypothesis k after `elapsed_s` seconds (clamped to [0, phase_end]).
  double Phase(int k, double elapsed_s) const;

  // For every hypothesis k with a finite live(k), out(k) = log p(t_k(elapsed_s), q); out(k) is
  // left untouched where live(k) is -inf. q has size dof(); scratch has size at least
  // ScratchSize(). Not checked; allocation-free.
  // skip_below (nats): a hypothesis whose log-density is provably below it gets out(k) = -inf
  // instead, without its exponentials (for a caller that floors the density there anyway);
  // -inf computes every one exactly. The bounds are exact: max_m of each component's term plus
  // log(components), and for all hypotheses at once each component's maximum over the phase.
  void LogDensities(double elapsed_s, const Eigen::Ref<const Eigen::VectorXd>& q,
                    const Eigen::Ref<const Eigen::VectorXd>& live, Eigen::Ref<Eigen::VectorXd> out,
                    Eigen::Ref<Eigen::VectorXd> scratch,
                    double skip_below = -std::numeric_limits<double>::infinity()) const;
  int ScratchSize() const { return 4 * padded_; }

 private:
  int dof_ = 0;
  int padded_ = 0;  // components rounded up to a multiple of 4 (the SIMD lane layout below)
  bool avx2_ = false;
  double phase_end_ = 0.0;
  double log_phase_end_ = 0.0;
  double prune_nats_ = 30.0;
  Eigen::VectorXd phase_rates_;  // per hypothesis
  Eigen::VectorXd log_prior_;    // per hypothesis
  Eigen::VectorXd mu_t_;         // per component (padded): phase mean
  Eigen::VectorXd base_;         // log w + log normalisers of N(t) and N(q | t); padding -inf
  Eigen::VectorXd quad_;         // 1 / var_t + |L^-1 g|^2
  // Component-interleaved ("structure of arrays") whitening: entry (r, c <= r) of every
  // component's lower-triangular L_m^-1 stored contiguously over m, so that one posture costs
  // dof (dof + 1) / 2 vectorised multiply-adds over the components.
  Eigen::VectorXd tri_;     // (dof (dof + 1) / 2) x padded
  Eigen::VectorXd offset_;  // dof x padded: (L_m^-1 mu_q,m)(r)
  Eigen::VectorXd gain_;    // dof x padded: (L_m^-1 g_m)(r), g = Sigma_qt / var_t
};

// Which experts score a class.
enum class ScorerKind {
  kPhaseChain,    // the phase chain only
  kSpeedMixture,  // the speed-marginalised joint GMM only
  kBoth,          // the sum of both (a product of experts)
};

// The outlier part of a class's per-posture likelihood: a Gaussian over the classifier features
// (e.g. the pooled distribution of every class's postures, the same for all classes). With
// weight w > 0 a posture x adds max(log((1 - w) p_c(x | earlier postures)), log(w p_bg(x) u))
// to class c's score instead of log p_c(x | earlier postures) (the larger term of the mixture
// with the outlier Gaussian, within log 2 of its log): for the speed mixture p_c(x | earlier) is
// the speed-averaged predictive density (the increment of its score; the hypotheses are updated
// and pruned as without outliers, so the cost per posture stays) and u = 1 / phase_end; for the
// chain it is each state's emission, u = 1. One posture that none of a class's training motions
// came near (a tracking glitch, an unusual detail of this person) then costs that class a
// bounded amount instead of hundreds of nats that outvote the rest of the motion. Immutable.
class OutlierModel {
 public:
  // Off (weight 0): the experts' likelihoods are used as they are.
  OutlierModel() = default;
  // mean: size dof; covariance: dof x dof, SPD; weight in [0, 1). Throws std::invalid_argument
  // for mismatched sizes, non-finite entries, a covariance that is not SPD or a weight outside
  // [0, 1).
  OutlierModel(const Eigen::Ref<const Eigen::VectorXd>& mean,
               const Eigen::Ref<const Eigen::MatrixXd>& covariance, double weight);

  // The pooled Gaussian (law of total covariance) of the q-marginals (dimensions 1..D-1) of the
  // equal-weight mixture of `joints` (GMMs over [phase, q], the same D >= 2). Throws
  // std::invalid_argument for no joints, different dimensions or a weight outside [0, 1).
  [[nodiscard]] static OutlierModel Pooled(const std::vector<const Gmm*>& joints, double weight);

  double weight() const { return weight_; }
  // Feature dimension (0 when off).
  int dof() const { return static_cast<int>(mean_.size()); }
  // log p_bg(q); q has size dof(); not checked. Requires dof() > 0.
  [[nodiscard]] double LogDensity(const Eigen::Ref<const Eigen::VectorXd>& q) const;

 private:
  double weight_ = 0.0;
  Eigen::VectorXd mean_;
  Eigen::MatrixXd whiten_;  // L^-1 of the covariance, lower triangular
  double log_norm_ = 0.0;
};

// What a ClassifierModel's experts score.
enum class FeatureKind {
  // The posture itself (dof values), with ClassifierModel::relative_dofs made relative to the
  // motion's first posture.
  kPosture,
  // Where the right hand has moved since the motion's first posture: HandDisplacement of the
  // 12-DoF human posture (motion::HumanModel with its default parameters), 3 values, m. The
  // experts have dof 3; postures still have the 12 DoF.
  kHandDisplacement,
};

// The right-hand tip's displacement from hand_first (its world position at the motion's first
// posture) to hand (its world position now), rotated about the vertical by -heading_first (the
// first posture's PelvisRotZ, rad) into the frame the person faced at the start: x forward,
// y left, z up, m. Zero at the first posture; independent of where the person stands and faces.
[[nodiscard]] Eigen::Vector3d HandDisplacement(const Eigen::Vector3d& hand,
                                               const Eigen::Vector3d& hand_first,
                                               double heading_first);

// The hand-displacement feature of posture q in a motion that started at posture q_first (both
// 12-DoF human postures): HandDisplacement of the default motion::HumanModel's hand positions
// and q_first's heading; what a kHandDisplacement model's experts are trained on. Throws
// std::invalid_argument for a posture that is not 12 finite values.
[[nodiscard]] Eigen::Vector3d HandDisplacementFeature(
    const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::VectorXd>& q_first);

// What the classifier needs, shared between all tracked people, and the calibration of the
// posterior. A class's score is the sum of the scores of the experts present: the phase chain
// (if `chains` is non-empty) and the speed mixture (if `mixtures` is non-empty); when both are
// present each must hold one entry per class. Immutable.
//
// relative_dofs lists the DoF (indices into q, increasing, unique) that the experts see relative
// to the first observed posture of the motion: feature_i = q_i - q_first,i (e.g. the pelvis
// translation and heading, so that where the person stands does not count as evidence). The
// experts of such a model must have been trained on the same features (the first sample of every
// training trajectory subtracted); the other DoF are used as they are.
//
// progress_step turns how far the person has moved into MotionClassifier::progress(): the
// largest distance from the first posture reached by a nominal (training) motion, in DoF units
// (the Euclidean norm of the posture difference, rad and m mixed), divided by its distinct
// postures minus one. Needed (> 0) when the calibration is keyed on progress; 0 = unknown.
struct ClassifierModel {
  std::vector<PhaseChain> chains;
  std::vector<SpeedMixture> mixtures;
  Calibration calibration;
  std::vector<int> relative_dofs;
  double progress_step = 0.0;
  // Robust per-posture likelihoods: empty = off; one entry = shared by every class; one per
  // class = class c uses entry c. Each entry's dof must match the experts'.
  std::vector<OutlierModel> outliers;
  // Where the speed mixture applies the outlier model: false = to the class's speed-averaged
  // per-posture increment (the hypotheses are scored and pruned as without it); true = to every
  // speed hypothesis's per-posture density.
  bool outlier_per_hypothesis = false;
  // What the experts score. kHandDisplacement needs experts of dof 3 and no relative_dofs.
  FeatureKind features = FeatureKind::kPosture;
  // A second model scoring the same postures with its own experts and features (e.g. the hand
  // displacement), for as many classes: a class's score is its experts' sum plus
  // companion_weight times the companion's score for that class (a product of experts, the
  // companion's tempered by the weight). Its calibration is not used (this model's applies to
  // the sum) and it must have no companion itself. Null = none.
  std::shared_ptr<const ClassifierModel> companion;
  // Weight of the companion's scores, finite and > 0 when there is a companion.
  double companion_weight = 0.0;
};

// Checks that `model`'s parts fit together; throws std::invalid_argument saying which does not:
// no experts, experts of different dof, chains and mixtures for different numbers of classes, an
// outlier model of another dof, a number of outlier models other than 0, 1 or the classes,
// relative_dofs that are not increasing indices in [0, dof), a negative or non-finite
// progress_step, a calibration keyed on progress without a progress_step > 0, hand-displacement
// features with experts of a dof other than 3 or with relative_dofs, or a companion that is
// itself invalid, has another number of classes or another posture size, has a companion of its
// own, or comes with a weight that is not finite and > 0.
void CheckClassifierModel(const ClassifierModel& model);

// The checked, immutable model MotionClassifiers share; throws like CheckClassifierModel.
[[nodiscard]] std::shared_ptr<const ClassifierModel> CheckedClassifierModel(ClassifierModel model);

// Online motion classifier for one tracked person. Feed postures one at a time with Update. The
// per-class score adds (a) the open-end forward log-likelihood of the postures seen so far under
// the class's phase chain (log-sum-exp over the current phase) and/or (b) the speed-marginalised
// joint log-likelihood log (1/H) sum_k exp(sum_i log p(t_k(time_i), q_i)) (Bayesian averaging over
// H speed hypotheses; running sums per hypothesis). Both are updated in O(1) per posture whatever
// the history length. With a companion model, its scores for the same postures are added,
// times ClassifierModel::companion_weight. Neither the motion's total duration nor its observed
// fraction is needed: the chain infers the phase, the mixture maps elapsed seconds to phase
// under each speed.
// Exact repeats of the previous posture (a sensor frame saved twice) carry no information and
// leave the scores unchanged (they do advance time). With the model's outlier models each
// posture's per-expert density is mixed with its class's outlier Gaussian (OutlierModel).
//
// Phase handling (live stream): the motion starts at the first posture after construction or
// Reset(); that posture defines time 0 and, for the model's relative_dofs, the reference
// posture. The speed mixture maps the elapsed time since then to a training phase under each
// speed hypothesis (clamped at the last phase: a motion that runs longer than every hypothesis
// predicts stays at the end), the phase chain infers the phase from the postures alone. Nothing
// uses the total length or the observed fraction of the motion, which a live stream does not
// know; the caller must Reset() when a new motion starts (e.g. after a rest).
class MotionClassifier {
 public:
  // Throws std::invalid_argument for a null model or one CheckClassifierModel refuses.
  explicit MotionClassifier(std::shared_ptr<const ClassifierModel> model);

  // DoF of the postures Update takes: the experts' dof, or 12 for hand-displacement features.
  int posture_dof() const { return static_cast<int>(last_q_.size()); }

  // Adds one posture (size dof, DoF units) observed at time_s (seconds, any origin).
  // Throws std::invalid_argument, leaving the state unchanged, when q has the wrong size or a
  // NaN/inf entry, time_s is not finite, or time_s is earlier than the previous posture's.
  // Returns false when the posture was an exact repeat of the previous one (ignored), else true.
  bool Update(double time_s, const Eigen::Ref<const Eigen::VectorXd>& q);

  // Forgets every posture (a new motion starts).
  void Reset();

  int num_classes() const { return num_classes_; }
  // Postures accepted by Update (repeats included) and distinct postures (repeats excluded).
  int postures() const { return postures_; }
  int distinct_postures() const { return distinct_; }
  // How far the motion has got, in nominal postures: 1 + (the largest distance from the first
  // posture reached so far, DoF units) / progress_step, >= 1 and non-decreasing;
  // distinct_postures() when the model has no progress_step; 1 before any posture. A motion
  // played more slowly reaches the same postures, so unlike the posture count this does not
  // grow with the duration, and sensor jitter does not add up over frames as a path length
  // would (it only shifts the distance by the jitter amplitude).
  double progress() const;
  // The knot coordinate the calibrated posterior uses (progress() or distinct_postures(), as
  // the model's calibration is keyed).
  double calibration_coordinate() const;
  // Raw per-class scores (nats): the sum of the experts' log-likelihoods (plus the weighted
  // companion's scores), size C; all 0 before any posture.
  const Eigen::VectorXd& scores() const { return scores_; }
  // Calibrated posterior over classes (size C, sums to 1) at calibration_coordinate(); uniform
  // before any posture.
  [[nodiscard]] Eigen::VectorXd Posterior() const;
  // Expected phase of each class in [0, 1], size C: the chain's posterior mean state / (J - 1)
  // when the model has chains, else the speed hypotheses' posterior mean phase / phase_end.
  [[nodiscard]] Eigen::VectorXd PhaseEstimate() const;

 private:
  // Update after its checks passed: never throws. Its steps, in order, for a distinct posture:
  bool Accept(double time_s, const Eigen::Ref<const Eigen::VectorXd>& q);
  // feature_ of posture q (relative DoF or hand displacement; `first`: q starts the motion).
  void ComputeFeatures(const Eigen::Ref<const Eigen::VectorXd>& q, bool first);
  // outlier_log_: log(w) + log p_bg(feature_) per outlier model.
  void ComputeOutlierLevels();
  // Forward step of every class's phase chain into chain_scores_.
  void AdvanceChains(bool first);
  // Every class's speed hypotheses scored at `elapsed` s into speed_scores_ / robust_speed_.
  void AdvanceSpeedMixtures(double elapsed);
  // scores_ from the experts' and the companion's scores.
  void SumScores();
  // Index of class c's outlier model.
  [[nodiscard]] Eigen::Index OutlierOf(int c) const;

  std::shared_ptr<const ClassifierModel> model_;
  int num_classes_ = 0;
  std::vector<Eigen::VectorXd> alpha_;  // per class: log forward variables, size J
  std::vector<Eigen::VectorXd>
      speed_ll_;                   // per class: running log-lik per hypothesis (-inf: pruned)
  Eigen::VectorXd speed_new_;      // scratch, size max hypotheses
  Eigen::VectorXd speed_scratch_;  // scratch of SpeedMixture::LogDensities
  Eigen::VectorXd chain_scores_;
  Eigen::VectorXd speed_scores_;
  Eigen::VectorXd robust_speed_;  // per class: sum of the robust per-posture increments
  Eigen::VectorXd scores_;
  double first_time_ = 0.0;
  Eigen::VectorXd last_q_;
  double reach_ = 0.0;           // largest distance from first_q_ so far, DoF units
  Eigen::VectorXd first_q_;      // the motion's first posture (reference of relative_dofs)
  Eigen::VectorXd feature_;      // scratch: q with relative_dofs made relative
  Eigen::VectorXd emission_;     // scratch, size max J
  Eigen::VectorXd next_;         // scratch, size max J
  Eigen::VectorXd outlier_log_;  // scratch: log(w) + log p_bg(x) per outlier model
  Eigen::VectorXd inlier_log_;   // log(1 - w) per outlier model
  Eigen::Vector3d hand_first_ = Eigen::Vector3d::Zero();  // hand at the first posture (world, m)
  // The companion model's classifier, owned and copied with this one (its state is this
  // motion's).
  struct Companion {
    Companion();
    Companion(const Companion& other);
    Companion& operator=(const Companion& other);
    Companion(Companion&& other) noexcept;
    Companion& operator=(Companion&& other) noexcept;
    ~Companion();
    std::unique_ptr<MotionClassifier> classifier;
  };
  Companion companion_;
  double last_time_ = 0.0;
  int postures_ = 0;
  int distinct_ = 0;
};

}  // namespace foresight::prediction
