#pragma once

#include <cstdint>
#include <vector>

#include "core/occupancy/grid_spec.h"
#include "core/occupancy/occupancy_predictor.h"

namespace foresight::occupancy {

// The occupancy of several people on one grid: the probability that at least one of them
// occupies a voxel, p(x) = 1 - prod_i (1 - p_i(x)), for independent per-person fields p_i. Kept
// incrementally: Update recomputes only the voxels the caller marks dirty. With one person the
// field is exactly theirs (the product form is evaluated as u <- u + p - u p, which returns p
// unchanged for one factor); with none it is 0. Not thread-safe for Update.
class OccupancyUnion : public OccupancyField {
 public:
  // The people's fields will be on `grid` and non-zero only on `support` (strictly increasing,
  // within the grid). Starts at 0 everywhere, version 0. Throws std::invalid_argument for a
  // support that is not strictly increasing or leaves the grid.
  OccupancyUnion(const GridSpec& grid, std::vector<int64_t> support);

  // Recomputes the voxels of `dirty` (strictly increasing, within the support) from `people`
  // (each on grid(), none null; any number, 0 included) and increments version(); changed()
  // then lists those whose value changed. The caller marks every voxel whose value may differ:
  // the changed() of each person's field since the last Update, and a joining or leaving
  // person's whole support. Throws std::invalid_argument, state unchanged, for a field on
  // another grid or a dirty list out of order or off the support.
  void Update(const std::vector<const OccupancyField*>& people, const std::vector<int64_t>& dirty);

 private:
  std::vector<uint8_t> on_support_;  // per voxel of the grid: 1 on the support
};

// The union of sorted index lists `a` and `b`, strictly increasing, into *out.
void MergeIndices(const std::vector<int64_t>& a, const std::vector<int64_t>& b,
                  std::vector<int64_t>* out);

}  // namespace foresight::occupancy
