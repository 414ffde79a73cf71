#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/occupancy/grid_spec.h"
#include "core/occupancy/swept_volume.h"
#include "core/occupancy/voxel_probability.h"

namespace foresight::occupancy {

// The voxels of a predicted occupancy field at or above a threshold, as a client holds them.
struct OccupancySnapshot {
  uint64_t version = 0;   // OccupancyPredictor::version() the voxels belong to
  float threshold = 0.f;  // probability; every voxel here has probability >= threshold
  std::vector<VoxelProbability> voxels;  // strictly increasing index
};

// What turns an OccupancySnapshot at version `from_version` into the field at `to_version`
// (thresholded the same way): voxels that entered the snapshot, left it (probability below
// `threshold`: drop them) or changed by more than the epsilon it was computed with.
struct OccupancyDelta {
  uint64_t from_version = 0;
  uint64_t to_version = 0;
  float threshold = 0.f;                  // the snapshot's threshold
  std::vector<VoxelProbability> changes;  // strictly increasing index, current probabilities
};

// A field of occupancy probabilities over one voxel grid, non-zero only on its support, as the
// planner reads it (values) and a client holds it (Snapshot, kept current by Delta). Each change
// of the field increments version(). Const methods may run concurrently with each other.
class OccupancyField {
 public:
  virtual ~OccupancyField() = default;

  const GridSpec& grid() const { return grid_; }
  // Voxels that can be non-zero, strictly increasing.
  const std::vector<int64_t>& support() const { return support_; }
  // Linear indices of the voxels whose value the last change of the field changed, strictly
  // increasing. Valid until the next change.
  const std::vector<int64_t>& changed() const { return changed_; }
  // Number of changes of the field so far.
  uint64_t version() const { return version_; }
  // The dense field, one probability per voxel of grid() (size grid().size()), for the planner.
  const Eigen::VectorXf& values() const { return values_; }
  // Probability of one voxel; 0 for an index outside the grid.
  float value(int64_t index) const {
    return index >= 0 && index < grid_.size() ? values_(index) : 0.f;
  }

  // The voxels with probability >= threshold. Throws std::invalid_argument unless
  // 0 < threshold <= 1.
  [[nodiscard]] OccupancySnapshot Snapshot(float threshold) const;

  // The changes that bring `previous` (a snapshot of this field, possibly already patched by
  // ApplyDelta) to the current field at previous.threshold: every voxel that entered or left it,
  // and every voxel in both whose probability differs from its value in `previous` by more than
  // `epsilon`. Patching the held snapshot with ApplyDelta after every call keeps it within epsilon
  // of the field. Throws std::invalid_argument for a negative or non-finite epsilon, or a
  // `previous` whose threshold is not in (0, 1] or whose voxels are not strictly increasing,
  // in the grid and at or above its threshold.
  [[nodiscard]] OccupancyDelta Delta(const OccupancySnapshot& previous, float epsilon) const;

 protected:
  OccupancyField() = default;
  OccupancyField(const OccupancyField&) = default;
  OccupancyField& operator=(const OccupancyField&) = default;

  GridSpec grid_;
  Eigen::VectorXf values_;
  std::vector<int64_t> support_;
  std::vector<int64_t> changed_;
  uint64_t version_ = 0;
};

// Options of OccupancyPredictor.
struct OccupancyPredictorParams {
  // How far the class probabilities given to Update may sum away from 1 (absolute).
  double sum_tolerance = 1e-6;
};

// Predicted occupancy p(x | xi) = sum_m p(C_m | xi) * 1[x in V_m] over one voxel grid, where V_m
// is the swept volume of motion class m and p(C_m | xi) the class posterior given to Update.
// Voxels belonging to exactly the same set of classes always hold the same value, so the field is
// kept per such "membership group": Update re-evaluates only the groups of the classes whose
// probability changed and rewrites only the voxels whose value changed. Each value is computed
// afresh from the current probabilities (summed in class order), never accumulated, so there is
// no drift however many updates run, and a one-hot posterior gives exactly 1 on that class's
// volume and 0 elsewhere. Not thread-safe for Update; const methods may run concurrently with each
// other.
class OccupancyPredictor : public OccupancyField {
 public:
  // One swept volume per class, all on the same grid. Starts with every class probability 0 (the
  // field is 0 everywhere). Throws std::invalid_argument for no classes, a null volume, volumes on
  // different grids, or a sum_tolerance that is negative or not finite.
  explicit OccupancyPredictor(std::vector<std::shared_ptr<const SweptVolume>> class_volumes,
                              const OccupancyPredictorParams& params = {});

  int num_classes() const { return static_cast<int>(classes_.size()); }
  const SweptVolume& class_volume(int m) const { return *classes_.at(static_cast<size_t>(m)); }
  // The class probabilities of the last Update (size num_classes()).
  const Eigen::VectorXd& class_probabilities() const { return weights_; }
  // Number of distinct class-membership groups among the support voxels.
  int num_groups() const { return static_cast<int>(group_classes_.size()); }

  // Sets the class posterior (size num_classes(), each finite and >= 0, summing to 1 within
  // params.sum_tolerance) and updates the field. Increments version(). Throws
  // std::invalid_argument, leaving the state unchanged, for anything else.
  void Update(const Eigen::Ref<const Eigen::VectorXd>& class_probabilities);
  // Sets every class probability to 0 (no prediction: the field is 0). Increments version().
  void Clear();

  // changed(): the voxels whose value the last Update or Clear changed; version(): the number
  // of successful Update and Clear calls so far.

 private:
  void SetWeights(const Eigen::VectorXd& weights);

  OccupancyPredictorParams params_;
  std::vector<std::shared_ptr<const SweptVolume>> classes_;
  Eigen::VectorXd weights_;
  Eigen::VectorXd new_weights_;                     // scratch for Update
  std::vector<int32_t> group_of_;                   // per support position: its group
  std::vector<std::vector<int>> group_classes_;     // per group: its classes, increasing
  std::vector<std::vector<int64_t>> group_voxels_;  // per group: its voxels, increasing
  std::vector<std::vector<int32_t>> class_groups_;  // per class: the groups containing it
  std::vector<float> group_value_;                  // per group: the current value
  // Scratch for Update, sized at construction.
  std::vector<uint8_t> group_touched_;
  std::vector<uint8_t> group_changed_;
  std::vector<int32_t> touched_groups_;
};

// Patches `snapshot` with `delta` (inserts, updates, and drops the voxels now below the threshold)
// and sets its version to delta.to_version. Throws std::invalid_argument, leaving it unchanged,
// if delta.from_version or delta.threshold differ from the snapshot's.
void ApplyDelta(const OccupancyDelta& delta, OccupancySnapshot* snapshot);

}  // namespace foresight::occupancy
