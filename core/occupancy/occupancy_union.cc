#include "core/occupancy/occupancy_union.h"

#include <algorithm>
#include <iterator>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/common/demand.h"

namespace foresight::occupancy {

OccupancyUnion::OccupancyUnion(const GridSpec& grid, std::vector<int64_t> support) {
  grid_ = grid;
  for (size_t k = 0; k < support.size(); ++k) {
    if (support[k] < 0 || support[k] >= grid.size() || (k > 0 && support[k] <= support[k - 1])) {
      throw std::invalid_argument("OccupancyUnion: support voxel " + std::to_string(k) +
                                  " (index " + std::to_string(support[k]) +
                                  ") is out of the grid or out of order");
    }
  }
  support_ = std::move(support);
  values_ = Eigen::VectorXf::Zero(grid_.size());
  on_support_.assign(static_cast<size_t>(grid_.size()), 0);
  for (const int64_t index : support_) on_support_[static_cast<size_t>(index)] = 1;
  changed_.reserve(support_.size());
}

void OccupancyUnion::Update(const std::vector<const OccupancyField*>& people,
                            const std::vector<int64_t>& dirty) {
  for (size_t i = 0; i < people.size(); ++i) {
    if (people[i] == nullptr || !(people[i]->grid() == grid_)) {
      throw std::invalid_argument("OccupancyUnion::Update: person " + std::to_string(i) +
                                  "'s field is missing or on another grid");
    }
  }
  for (size_t k = 0; k < dirty.size(); ++k) {
    const int64_t index = dirty[k];
    if (index < 0 || index >= grid_.size() || !on_support_[static_cast<size_t>(index)] ||
        (k > 0 && index <= dirty[k - 1])) {
      throw std::invalid_argument("OccupancyUnion::Update: dirty voxel " + std::to_string(k) +
                                  " (index " + std::to_string(index) +
                                  ") is off the support or out of order");
    }
  }
  ++version_;
  changed_.clear();
  for (const int64_t index : dirty) {
    double u = 0.0;
    for (const OccupancyField* person : people) {
      const double p = person->values()(index);
      u = u + p - u * p;
    }
    const float value = static_cast<float>(u);
    if (value != values_(index)) {
      values_(index) = value;
      changed_.push_back(index);
    }
  }
}

void MergeIndices(const std::vector<int64_t>& a, const std::vector<int64_t>& b,
                  std::vector<int64_t>* out) {
  FORESIGHT_DEMAND(out != nullptr && out != &a && out != &b);
  out->clear();
  std::set_union(a.begin(), a.end(), b.begin(), b.end(), std::back_inserter(*out));
}

}  // namespace foresight::occupancy
