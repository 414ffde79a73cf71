#include "core/occupancy/occupancy_predictor.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/common/demand.h"

namespace foresight::occupancy {

namespace {

std::string Join(const Eigen::Ref<const Eigen::VectorXd>& v) {
  std::ostringstream out;
  out << "[";
  for (Eigen::Index i = 0; i < v.size(); ++i) out << (i ? ", " : "") << v(i);
  out << "]";
  return out.str();
}

void ValidateThreshold(const char* who, float threshold) {
  if (!(threshold > 0.f && threshold <= 1.f)) {
    throw std::invalid_argument(std::string(who) + ": threshold must be in (0, 1], got " +
                                std::to_string(threshold));
  }
}

}  // namespace

OccupancyPredictor::OccupancyPredictor(
    std::vector<std::shared_ptr<const SweptVolume>> class_volumes,
    const OccupancyPredictorParams& params)
    : params_(params), classes_(std::move(class_volumes)) {
  if (classes_.empty()) {
    throw std::invalid_argument("OccupancyPredictor: needs at least one class volume");
  }
  for (size_t m = 0; m < classes_.size(); ++m) {
    if (!classes_[m]) {
      throw std::invalid_argument("OccupancyPredictor: class volume " + std::to_string(m) +
                                  " is null");
    }
    if (!(classes_[m]->grid() == classes_[0]->grid())) {
      throw std::invalid_argument("OccupancyPredictor: class volume " + std::to_string(m) +
                                  " is on a different grid from class volume 0");
    }
  }
  if (!(std::isfinite(params_.sum_tolerance) && params_.sum_tolerance >= 0.0)) {
    throw std::invalid_argument("OccupancyPredictor: sum_tolerance must be finite and >= 0, got " +
                                std::to_string(params_.sum_tolerance));
  }
  grid_ = classes_[0]->grid();
  const int num_classes = static_cast<int>(classes_.size());
  weights_ = Eigen::VectorXd::Zero(num_classes);
  new_weights_ = Eigen::VectorXd::Zero(num_classes);
  values_ = Eigen::VectorXf::Zero(grid_.size());

  // The support: the union of the class volumes.
  size_t total = 0;
  for (const auto& volume : classes_) total += volume->indices().size();
  support_.reserve(total);
  for (const auto& volume : classes_) {
    support_.insert(support_.end(), volume->indices().begin(), volume->indices().end());
  }
  std::sort(support_.begin(), support_.end());
  support_.erase(std::unique(support_.begin(), support_.end()), support_.end());
  const size_t support_size = support_.size();

  // Membership of every support voxel as a bit row, one bit per class.
  const size_t words = (static_cast<size_t>(num_classes) + 63) / 64;
  std::vector<uint64_t> membership(support_size * words, 0);
  for (int m = 0; m < num_classes; ++m) {
    size_t position = 0;
    for (const int64_t index : classes_[static_cast<size_t>(m)]->indices()) {
      // Both lists increase, so a forward scan finds every position.
      while (support_[position] != index) ++position;
      membership[position * words + static_cast<size_t>(m) / 64] |= uint64_t{1} << (m % 64);
    }
  }

  // Voxels with equal rows form one group.
  std::vector<size_t> order(support_size);
  for (size_t i = 0; i < support_size; ++i) order[i] = i;
  const auto row_less = [&](size_t a, size_t b) {
    return std::lexicographical_compare(
        membership.begin() + a * words, membership.begin() + (a + 1) * words,
        membership.begin() + b * words, membership.begin() + (b + 1) * words);
  };
  std::stable_sort(order.begin(), order.end(), row_less);
  group_of_.assign(support_size, -1);
  for (size_t k = 0; k < support_size; ++k) {
    const size_t position = order[k];
    if (k == 0 || row_less(order[k - 1], position)) {
      std::vector<int> group_classes;
      for (int m = 0; m < num_classes; ++m) {
        if ((membership[position * words + static_cast<size_t>(m) / 64] >> (m % 64)) & 1u) {
          group_classes.push_back(m);
        }
      }
      group_classes_.push_back(std::move(group_classes));
      group_voxels_.emplace_back();
    }
    const int32_t group = static_cast<int32_t>(group_classes_.size() - 1);
    group_of_[position] = group;
  }
  // Fill the voxel lists in support order so that each is increasing.
  for (size_t position = 0; position < support_size; ++position) {
    group_voxels_[static_cast<size_t>(group_of_[position])].push_back(support_[position]);
  }
  class_groups_.assign(static_cast<size_t>(num_classes), {});
  for (size_t g = 0; g < group_classes_.size(); ++g) {
    for (const int m : group_classes_[g]) {
      class_groups_[static_cast<size_t>(m)].push_back(static_cast<int32_t>(g));
    }
  }
  const size_t num_groups = group_classes_.size();
  group_value_.assign(num_groups, 0.f);
  group_touched_.assign(num_groups, 0);
  group_changed_.assign(num_groups, 0);
  touched_groups_.reserve(num_groups);
  changed_.reserve(support_size);
}

void OccupancyPredictor::Update(const Eigen::Ref<const Eigen::VectorXd>& class_probabilities) {
  const Eigen::Index n = static_cast<Eigen::Index>(classes_.size());
  if (class_probabilities.size() != n) {
    throw std::invalid_argument("OccupancyPredictor::Update: expected " + std::to_string(n) +
                                " class probabilities, got " +
                                std::to_string(class_probabilities.size()));
  }
  double sum = 0.0;
  for (Eigen::Index m = 0; m < n; ++m) {
    const double p = class_probabilities(m);
    if (!(std::isfinite(p) && p >= 0.0)) {
      throw std::invalid_argument("OccupancyPredictor::Update: class probability " +
                                  std::to_string(m) + " is " + std::to_string(p) +
                                  " (must be finite and >= 0) in " + Join(class_probabilities));
    }
    sum += p;
  }
  if (!(std::abs(sum - 1.0) <= params_.sum_tolerance)) {
    throw std::invalid_argument("OccupancyPredictor::Update: class probabilities sum to " +
                                std::to_string(sum) + ", not 1 (tolerance " +
                                std::to_string(params_.sum_tolerance) +
                                "): " + Join(class_probabilities));
  }
  // Adding +0.0 turns a -0.0 into +0.0, so a zero weight is always the same bits.
  for (Eigen::Index m = 0; m < n; ++m) new_weights_(m) = class_probabilities(m) + 0.0;
  SetWeights(new_weights_);
}

void OccupancyPredictor::Clear() {
  new_weights_.setZero();
  SetWeights(new_weights_);
}

void OccupancyPredictor::SetWeights(const Eigen::VectorXd& weights) {
  // Groups that hold a class whose probability changed.
  touched_groups_.clear();
  for (size_t m = 0; m < classes_.size(); ++m) {
    const Eigen::Index mi = static_cast<Eigen::Index>(m);
    if (weights(mi) == weights_(mi)) continue;
    for (const int32_t g : class_groups_[m]) {
      if (!group_touched_[static_cast<size_t>(g)]) {
        group_touched_[static_cast<size_t>(g)] = 1;
        touched_groups_.push_back(g);
      }
    }
  }
  weights_ = weights;
  ++version_;

  // Re-evaluate them from scratch, in class order.
  changed_.clear();
  size_t changed_voxels = 0;
  for (const int32_t g : touched_groups_) {
    const size_t gi = static_cast<size_t>(g);
    group_touched_[gi] = 0;
    double sum = 0.0;
    for (const int m : group_classes_[gi]) sum += weights_(m);
    const float value = static_cast<float>(sum);
    if (value != group_value_[gi]) {
      group_value_[gi] = value;
      group_changed_[gi] = 1;
      changed_voxels += group_voxels_[gi].size();
    }
  }
  if (changed_voxels == 0) return;

  if (8 * changed_voxels >= support_.size()) {
    // A large part of the support changed: one ordered pass over it yields the changed list
    // already sorted, cheaper than sorting that many indices.
    for (size_t position = 0; position < support_.size(); ++position) {
      const size_t g = static_cast<size_t>(group_of_[position]);
      if (group_changed_[g]) {
        const int64_t index = support_[position];
        values_(index) = group_value_[g];
        changed_.push_back(index);
      }
    }
  } else {
    for (const int32_t g : touched_groups_) {
      const size_t gi = static_cast<size_t>(g);
      if (!group_changed_[gi]) continue;
      for (const int64_t index : group_voxels_[gi]) {
        values_(index) = group_value_[gi];
        changed_.push_back(index);
      }
    }
    std::sort(changed_.begin(), changed_.end());
  }
  for (const int32_t g : touched_groups_) group_changed_[static_cast<size_t>(g)] = 0;
}

OccupancySnapshot OccupancyField::Snapshot(float threshold) const {
  ValidateThreshold("OccupancyField::Snapshot", threshold);
  OccupancySnapshot snapshot;
  snapshot.version = version_;
  snapshot.threshold = threshold;
  for (const int64_t index : support_) {
    const float value = values_(index);
    if (value >= threshold) snapshot.voxels.push_back({index, value});
  }
  return snapshot;
}

OccupancyDelta OccupancyField::Delta(const OccupancySnapshot& previous, float epsilon) const {
  if (!(std::isfinite(epsilon) && epsilon >= 0.f)) {
    throw std::invalid_argument("OccupancyField::Delta: epsilon must be finite and >= 0, got " +
                                std::to_string(epsilon));
  }
  const float threshold = previous.threshold;
  ValidateThreshold("OccupancyField::Delta", threshold);
  const std::vector<VoxelProbability>& held = previous.voxels;
  for (size_t k = 0; k < held.size(); ++k) {
    const VoxelProbability& v = held[k];
    if (v.index < 0 || v.index >= grid_.size() || (k > 0 && v.index <= held[k - 1].index) ||
        !(v.probability >= threshold)) {
      throw std::invalid_argument(
          "OccupancyField::Delta: previous snapshot voxel " + std::to_string(k) + " (index " +
          std::to_string(v.index) + ", probability " + std::to_string(v.probability) +
          ") is out of the grid, out of order or below the threshold " + std::to_string(threshold));
    }
  }

  OccupancyDelta delta;
  delta.from_version = previous.version;
  delta.to_version = version_;
  delta.threshold = threshold;
  // Merge the held voxels with the support; outside both, the value is 0 then and now.
  size_t i = 0;
  size_t j = 0;
  while (i < held.size() || j < support_.size()) {
    const int64_t a = i < held.size() ? held[i].index : grid_.size();
    const int64_t b = j < support_.size() ? support_[j] : grid_.size();
    const int64_t index = std::min(a, b);
    const bool was_in = a == index;
    const float now = values_(index);
    const bool is_in = now >= threshold;
    if (was_in != is_in || (was_in && std::abs(now - held[i].probability) > epsilon)) {
      delta.changes.push_back({index, now});
    }
    if (a == index) ++i;
    if (b == index) ++j;
  }
  return delta;
}

void ApplyDelta(const OccupancyDelta& delta, OccupancySnapshot* snapshot) {
  FORESIGHT_DEMAND(snapshot != nullptr);
  if (delta.from_version != snapshot->version || delta.threshold != snapshot->threshold) {
    throw std::invalid_argument(
        "ApplyDelta: the delta goes from version " + std::to_string(delta.from_version) +
        " at threshold " + std::to_string(delta.threshold) + ", the snapshot is version " +
        std::to_string(snapshot->version) + " at threshold " + std::to_string(snapshot->threshold));
  }
  const std::vector<VoxelProbability>& held = snapshot->voxels;
  const std::vector<VoxelProbability>& changes = delta.changes;
  for (size_t k = 1; k < changes.size(); ++k) {
    if (changes[k].index <= changes[k - 1].index) {
      throw std::invalid_argument("ApplyDelta: change " + std::to_string(k) + " (index " +
                                  std::to_string(changes[k].index) + ") is out of order");
    }
  }
  std::vector<VoxelProbability> merged;
  merged.reserve(held.size() + changes.size());
  size_t i = 0;
  size_t j = 0;
  while (i < held.size() || j < changes.size()) {
    if (j == changes.size() || (i < held.size() && held[i].index < changes[j].index)) {
      merged.push_back(held[i++]);
      continue;
    }
    if (i < held.size() && held[i].index == changes[j].index) ++i;  // replaced or dropped
    if (changes[j].probability >= delta.threshold) merged.push_back(changes[j]);
    ++j;
  }
  snapshot->voxels = std::move(merged);
  snapshot->version = delta.to_version;
}

}  // namespace foresight::occupancy
