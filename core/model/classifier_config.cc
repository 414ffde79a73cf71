#include "core/model/classifier_config.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "core/motion/human_model.h"

namespace foresight::model {
namespace {

[[noreturn]] void Invalid(const std::string& field, const std::string& range, double value) {
  throw std::invalid_argument("classifier " + field + " must be " + range + ", got " +
                              std::to_string(value));
}

bool Finite(double v) { return std::isfinite(v); }

}  // namespace

std::vector<int> DefaultRelativeDofs() {
  return {static_cast<int>(motion::HumanDof::kPelvisTransX),
          static_cast<int>(motion::HumanDof::kPelvisTransY),
          static_cast<int>(motion::HumanDof::kPelvisTransZ)};
}

prediction::SpeedMixtureParams UnmeasuredSpeed() {
  prediction::SpeedMixtureParams s;
  s.index_rate = 0.0;
  return s;
}

void ValidateClassifierConfig(const ClassifierConfig& c) {
  for (size_t i = 0; i < c.relative_dofs.size(); ++i) {
    const int d = c.relative_dofs[i];
    if (d < 0 || d >= motion::kHumanDof || (i > 0 && d <= c.relative_dofs[i - 1])) {
      throw std::invalid_argument("classifier relative DoF must be increasing indices in [0, " +
                                  std::to_string(motion::kHumanDof) + "), got " +
                                  std::to_string(d) + " at position " + std::to_string(i));
    }
  }
  if (!(c.time_scale >= 0.0) || !Finite(c.time_scale)) {
    Invalid("time scale", "finite and >= 0 (0 = automatic)", c.time_scale);
  }
  if (!(c.covariance_floor > 0.0) || !Finite(c.covariance_floor)) {
    Invalid("covariance floor", "finite and > 0", c.covariance_floor);
  }
  if (c.chain.states < 2) Invalid("chain states", ">= 2", c.chain.states);
  if (!(c.chain.covariance_floor > 0.0)) {
    Invalid("chain covariance floor", "> 0", c.chain.covariance_floor);
  }
  if (!(c.chain.nominal_postures >= 0.0) || !Finite(c.chain.nominal_postures)) {
    Invalid("chain nominal postures", "finite and >= 0 (0 = measured)", c.chain.nominal_postures);
  }
  if (c.speed.hypotheses < 1) Invalid("speed hypotheses", ">= 1", c.speed.hypotheses);
  if (!(c.speed.min_speed > 0.0 && c.speed.max_speed >= c.speed.min_speed) ||
      !Finite(c.speed.max_speed)) {
    Invalid("speed range", "0 < min <= max, finite (max shown)", c.speed.max_speed);
  }
  if (!(c.speed.index_rate >= 0.0) || !Finite(c.speed.index_rate)) {
    Invalid("speed index rate", "finite and >= 0 (0 = measured)", c.speed.index_rate);
  }
  if (!(c.speed.covariance_floor >= 0.0)) {
    Invalid("speed covariance floor", ">= 0", c.speed.covariance_floor);
  }
  if (!(c.speed.prior_log_sd >= 0.0)) Invalid("speed prior", ">= 0", c.speed.prior_log_sd);
  if (!(c.speed.prune_nats > 0.0)) Invalid("speed prune threshold", "> 0", c.speed.prune_nats);
  if (!(c.progress_step >= 0.0) || !Finite(c.progress_step)) {
    Invalid("progress step", "finite and >= 0 (0 = measured)", c.progress_step);
  }
  if (!(c.outlier_weight >= 0.0 && c.outlier_weight < 1.0)) {
    Invalid("outlier weight", "in [0, 1)", c.outlier_weight);
  }
  if (!(c.hand_weight >= 0.0) || !Finite(c.hand_weight)) {
    Invalid("hand weight", "finite and >= 0", c.hand_weight);
  }
  if (c.hand_components < 1) Invalid("hand components", ">= 1", c.hand_components);
  if (!(c.frame_period > 0.0) || !Finite(c.frame_period)) {
    Invalid("frame period", "finite and > 0 s", c.frame_period);
  }
  if (c.calibration_knots < 1) Invalid("calibration knots", ">= 1", c.calibration_knots);
}

}  // namespace foresight::model
