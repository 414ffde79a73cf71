#include "core/planning/trajectory_cost.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "core/common/demand.h"

namespace foresight::planning {
namespace {

// Smallest ball (about the box centre of the columns) containing spheres or points.
void BoundingBall(const Eigen::Matrix3Xd& centres, const Eigen::VectorXd* radii,
                  Eigen::Vector3d* centre, double* radius) {
  if (centres.cols() == 0) {
    centre->setZero();
    *radius = 0.0;
    return;
  }
  const Eigen::Vector3d lo = centres.rowwise().minCoeff();
  const Eigen::Vector3d hi = centres.rowwise().maxCoeff();
  *centre = 0.5 * (lo + hi);
  double r = 0.0;
  for (Eigen::Index i = 0; i < centres.cols(); ++i) {
    r = std::max(r, (centres.col(i) - *centre).norm() + (radii ? (*radii)[i] : 0.0));
  }
  *radius = r;
}

}  // namespace

TrajectoryCost::TrajectoryCost(std::shared_ptr<const RobotModel> robot,
                               std::shared_ptr<const SignedDistanceField> sdf,
                               const CostParams& params,
                               std::shared_ptr<const InterferenceField> interference)
    : robot_(std::move(robot)),
      sdf_(std::move(sdf)),
      interference_(std::move(interference)),
      params_(params) {
  if (!robot_) throw std::invalid_argument("TrajectoryCost: robot model is null");
  if (!sdf_) throw std::invalid_argument("TrajectoryCost: signed distance field is null");
  ValidateParams(params_);
  Pack();
}

void TrajectoryCost::ValidateParams(const CostParams& p) {
  const auto check = [](const char* name, double v) {
    if (!(v >= 0.0 && std::isfinite(v))) {
      std::ostringstream msg;
      msg << "CostParams: " << name << " must be finite and >= 0, got " << v;
      throw std::invalid_argument(msg.str());
    }
  };
  check("obstacle_weight", p.obstacle_weight);
  check("clearance", p.clearance);
  check("smoothness_weight", p.smoothness_weight);
  check("interference_weight", p.interference_weight);
  check("length_weight", p.length_weight);
  if (!(p.max_sphere_step > 0.0 && std::isfinite(p.max_sphere_step))) {
    std::ostringstream msg;
    msg << "CostParams: max_sphere_step must be positive and finite, got " << p.max_sphere_step;
    throw std::invalid_argument(msg.str());
  }
}

void TrajectoryCost::Pack() {
  const std::vector<CollisionSphere>& spheres = robot_->spheres();
  const std::vector<BodyPoint>& points = robot_->points();
  int total_static = 0;
  frames_.assign(static_cast<size_t>(robot_->num_frames()), FrameGeometry{});
  for (int f = 0; f < robot_->num_frames(); ++f) {
    FrameGeometry& g = frames_[static_cast<size_t>(f)];
    int count = 0;
    const auto [sb, se] = robot_->sphere_range(f);
    for (int i = sb; i < se; ++i) count += spheres[i].check_static ? 1 : 0;
    g.sphere_centres.resize(3, count);
    g.sphere_radii.resize(count);
    int c = 0;
    for (int i = sb; i < se; ++i) {
      if (!spheres[i].check_static) continue;
      g.sphere_centres.col(c) = spheres[i].p_FC;
      g.sphere_radii[c] = spheres[i].radius;
      ++c;
    }
    BoundingBall(g.sphere_centres, &g.sphere_radii, &g.sphere_ball_centre, &g.sphere_ball_radius);
    for (int j = 0; j < f; ++j) {
      g.lever[static_cast<size_t>(j)] =
          robot_->Lever(j, f, g.sphere_ball_centre.norm() + g.sphere_ball_radius);
    }
    total_static += count;
    const auto [pb, pe] = robot_->point_range(f);
    g.points.resize(3, pe - pb);
    for (int i = pb; i < pe; ++i) g.points.col(i - pb) = points[i].p_FP;
    BoundingBall(g.points, nullptr, &g.point_ball_centre, &g.point_ball_radius);
    g.sphere_columns = g.sphere_centres.transpose();
    g.point_columns = g.points.transpose();
  }
  FORESIGHT_DEMAND(total_static <= CostWorkspace::kMaxBatch &&
                   static_cast<int>(robot_->points().size()) <= CostWorkspace::kMaxBatch);
}

TrajectoryCost TrajectoryCost::WithInterference(
    std::shared_ptr<const InterferenceField> interference) const {
  TrajectoryCost copy = *this;
  copy.interference_ = std::move(interference);
  return copy;
}

TrajectoryCost TrajectoryCost::WithParams(const CostParams& params) const {
  ValidateParams(params);
  TrajectoryCost copy = *this;
  copy.params_ = params;
  return copy;
}

void TrajectoryCost::ComputeTerms(CostWorkspace& ws, WaypointTerms* terms) const {
  SphereTerms(ws.fk, ws, nullptr, nullptr, terms);
  PointTerms(ws, terms);
}

void TrajectoryCost::SphereTerms(const FkWorkspace& fk, CostWorkspace& ws, const bool* only,
                                 double* gap, WaypointTerms* terms) const {
  const SignedDistanceField& sdf = *sdf_;
  const double clearance = params_.clearance;
  // World centres of the spheres of every link that is not skipped, looked up in one batch.
  double* x = ws.x.data();
  double* y = ws.y.data();
  double* z = ws.z.data();
  double* radius = ws.radius.data();
  double* threshold = ws.threshold.data();
  double* distance = ws.distance.data();
  // Frame of each batch entry's first sphere, to attribute gaps after the lookup.
  std::array<int, kMaxFrames> first{};
  int count = 0;
  const int frames = static_cast<int>(frames_.size());
  for (int f = 1; f < frames; ++f) {
    const FrameGeometry& g = frames_[static_cast<size_t>(f)];
    const int n = static_cast<int>(g.sphere_radii.size());
    first[static_cast<size_t>(f)] = -1;
    if (gap != nullptr) gap[f] = std::numeric_limits<double>::infinity();
    if (n == 0 || (only != nullptr && !only[f])) continue;
    const Eigen::Matrix3d& R = fk.R_WF[f];
    const Eigen::Vector3d& p = fk.p_WF[f];
    // Skip the whole link when even a lower bound of the distance at its ball clears the margin.
    const Eigen::Vector3d ball = R * g.sphere_ball_centre + p;
    const double margin = g.sphere_ball_radius + clearance;
    const double coarse = sdf.CoarseLowerBound(ball);
    if (coarse >= margin) {
      if (gap != nullptr) gap[f] = coarse - g.sphere_ball_radius;
      continue;
    }
    const double fine = sdf.LowerBound(ball);
    if (fine >= margin) {
      if (gap != nullptr) gap[f] = fine - g.sphere_ball_radius;
      continue;
    }
    const double* cx = g.sphere_columns.col(0).data();
    const double* cy = g.sphere_columns.col(1).data();
    const double* cz = g.sphere_columns.col(2).data();
    const double* r = g.sphere_radii.data();
    double* wx = &x[count];
    double* wy = &y[count];
    double* wz = &z[count];
    for (int i = 0; i < n; ++i) {
      wx[i] = R(0, 0) * cx[i] + R(0, 1) * cy[i] + R(0, 2) * cz[i] + p.x();
      wy[i] = R(1, 0) * cx[i] + R(1, 1) * cy[i] + R(1, 2) * cz[i] + p.y();
      wz[i] = R(2, 0) * cx[i] + R(2, 1) * cy[i] + R(2, 2) * cz[i] + p.z();
    }
    for (int i = 0; i < n; ++i) {
      radius[count + i] = r[i];
      // Beyond r + clearance the exact value does not matter (no cost, no collision).
      threshold[count + i] = r[i] + clearance;
    }
    first[static_cast<size_t>(f)] = count;
    count += n;
  }
  sdf.DistancesBelow(x, y, z, threshold, count, distance);
  double penetration = 0.0;
  bool hit = false;
  double worst = 0.0;
  for (int i = 0; i < count; ++i) {
    const double d = distance[i];
    const double excess = threshold[i] - d;
    if (excess > 0.0) penetration += excess;
    if (d < radius[i]) {
      hit = true;
      worst = std::max(worst, radius[i] - d);
    }
  }
  if (gap != nullptr) {
    // A distance at or above its threshold is itself only a lower bound: still a lower bound of
    // the gap.
    for (int f = 1; f < frames; ++f) {
      const int b = first[static_cast<size_t>(f)];
      if (b < 0) continue;
      const int n = static_cast<int>(frames_[static_cast<size_t>(f)].sphere_radii.size());
      double g = std::numeric_limits<double>::infinity();
      for (int i = b; i < b + n; ++i) g = std::min(g, distance[i] - radius[i]);
      gap[f] = g;
    }
  }
  terms->penetration = penetration;
  terms->collides = hit;
  terms->max_penetration = worst;
}

void TrajectoryCost::PointTerms(CostWorkspace& ws, WaypointTerms* terms) const {
  const FkWorkspace& fk = ws.fk;
  double* x = ws.x.data();
  double* y = ws.y.data();
  double* z = ws.z.data();
  const int frames = static_cast<int>(frames_.size());
  double occupancy = 0.0;
  const InterferenceField* field = interference_.get();
  if (field != nullptr && params_.interference_weight > 0.0 && !field->support_W().isEmpty()) {
    const Eigen::AlignedBox3d& support = field->support_W();
    // The points of every link not skipped, looked up in one batch (reusing the sphere arrays).
    int points = 0;
    for (int f = 1; f < frames; ++f) {
      const FrameGeometry& g = frames_[static_cast<size_t>(f)];
      const Eigen::Index n = g.points.cols();
      if (n == 0) continue;
      const Eigen::Matrix3d& R = fk.R_WF[f];
      const Eigen::Vector3d& p = fk.p_WF[f];
      // Skip links whose points all lie outside the box of non-zero voxels.
      const Eigen::Vector3d ball = R * g.point_ball_centre + p;
      if (support.exteriorDistance(ball) > g.point_ball_radius) continue;
      const double* cx = g.point_columns.col(0).data();
      const double* cy = g.point_columns.col(1).data();
      const double* cz = g.point_columns.col(2).data();
      double* wx = &x[points];
      double* wy = &y[points];
      double* wz = &z[points];
      for (Eigen::Index i = 0; i < n; ++i) {
        wx[i] = R(0, 0) * cx[i] + R(0, 1) * cy[i] + R(0, 2) * cz[i] + p.x();
        wy[i] = R(1, 0) * cx[i] + R(1, 1) * cy[i] + R(1, 2) * cz[i] + p.y();
        wz[i] = R(2, 0) * cx[i] + R(2, 1) * cy[i] + R(2, 2) * cz[i] + p.z();
      }
      points += static_cast<int>(n);
    }
    occupancy = field->SumAt(x, y, z, points);
  }
  terms->occupancy = occupancy;
}

double TrajectoryCost::SegmentPenetration(const double* a, const double* b, SegmentCheck check,
                                          CostWorkspace& ws, bool* collides,
                                          double* max_penetration) const {
  // A point moving delta along the segment is within u * delta of its place at a and
  // (1 - u) * delta of its place at b; the interpolated distance field changes by at most
  // sqrt(3) per metre (each axis derivative is at most 1), so a frame whose gaps at the two ends
  // leave (gap_a + gap_b - sqrt(3) delta) / 2 >= 0 cannot collide in between.
  constexpr double kFieldSlope = 1.7320508075688772;
  const int dof = robot_->dof();
  const int frames = static_cast<int>(frames_.size());
  double largest = 0.0;
  bool any = false;
  for (int f = 1; f < frames; ++f) {
    ws.sample_frame[static_cast<size_t>(f)] = false;
    const FrameGeometry& g = frames_[static_cast<size_t>(f)];
    if (g.sphere_radii.size() == 0) continue;
    // Only where a collision (d < r) could hide between the waypoints: within the margin the
    // waypoints' own cost already steers the plan.
    const double gaps = ws.gap_before[static_cast<size_t>(f)] + ws.gap_now[static_cast<size_t>(f)];
    double delta = 0.0;
    for (int j = 0; j < f; ++j) delta += g.lever[static_cast<size_t>(j)] * std::abs(b[j] - a[j]);
    if (gaps - kFieldSlope * delta >= 0.0) continue;
    if (check == SegmentCheck::kChords) {
      // Along the chords a sphere centre moves at most as far as the ball's centre plus the
      // ball's radius times the rotation's change (spectral norm <= Frobenius norm): often
      // much less than the levers bound.
      const size_t i = static_cast<size_t>(f);
      const Eigen::Matrix3d dR = ws.fk.R_WF[i] - ws.fk_before.R_WF[i];
      delta = std::min(delta,
                       (dR * g.sphere_ball_centre + ws.fk.p_WF[i] - ws.fk_before.p_WF[i]).norm() +
                           g.sphere_ball_radius * dR.norm());
      if (gaps - kFieldSlope * delta >= 0.0) continue;
    }
    ws.sample_frame[static_cast<size_t>(f)] = true;
    largest = std::max(largest, delta);
    any = true;
  }
  *collides = false;
  if (!any) return 0.0;
  // Rollouts are sampled no farther apart than the clearance: a sphere crossing an obstacle then
  // has a sample within half the clearance of it, which costs.
  const double spacing = check == SegmentCheck::kSampled
                             ? params_.max_sphere_step
                             : std::max(params_.max_sphere_step, params_.clearance);
  const int steps = std::max(2, static_cast<int>(std::ceil(largest / spacing)));
  double sum = 0.0;
  WaypointTerms terms;
  for (int k = 1; k < steps; ++k) {
    const double u = static_cast<double>(k) / steps;
    if (check == SegmentCheck::kSampled) {
      for (int j = 0; j < dof; ++j) ws.between[static_cast<size_t>(j)] = a[j] + u * (b[j] - a[j]);
      robot_->ForwardKinematics(Eigen::Map<const Eigen::VectorXd>(ws.between.data(), dof),
                                ws.fk_between);
    } else {
      // Every point of a frame at (1 - u) X_a + u X_b: on the chord between its two places, and
      // within the frame's sphere ball (an average of rotations does not stretch).
      for (int f = 1; f < frames; ++f) {
        if (!ws.sample_frame[static_cast<size_t>(f)]) continue;
        const size_t i = static_cast<size_t>(f);
        ws.fk_between.R_WF[i] = (1.0 - u) * ws.fk_before.R_WF[i] + u * ws.fk.R_WF[i];
        ws.fk_between.p_WF[i] = (1.0 - u) * ws.fk_before.p_WF[i] + u * ws.fk.p_WF[i];
      }
    }
    SphereTerms(ws.fk_between, ws, ws.sample_frame.data(), nullptr, &terms);
    sum += terms.penetration;
    if (terms.collides) *collides = true;
    *max_penetration = std::max(*max_penetration, terms.max_penetration);
  }
  return sum / steps;
}

double TrajectoryCost::StateCost(const Eigen::Ref<const Eigen::VectorXd>& q, CostWorkspace& ws,
                                 bool* collides, double* max_penetration) const {
  robot_->ForwardKinematics(q, ws.fk);
  WaypointTerms terms;
  ComputeTerms(ws, &terms);
  if (collides != nullptr) *collides = terms.collides;
  if (max_penetration != nullptr) {
    *max_penetration = std::max(*max_penetration, terms.max_penetration);
  }
  return params_.obstacle_weight * terms.penetration +
         params_.interference_weight * terms.occupancy;
}

CostBreakdown TrajectoryCost::Evaluate(const Eigen::Ref<const Eigen::MatrixXd>& trajectory,
                                       double dt, CostWorkspace& ws,
                                       Eigen::Ref<Eigen::VectorXd> state_costs,
                                       SegmentCheck segments) const {
  const int dof = robot_->dof();
  if (trajectory.rows() != dof || trajectory.cols() < 2 ||
      state_costs.size() != trajectory.cols() || !(dt > 0.0 && std::isfinite(dt))) {
    std::ostringstream msg;
    msg << "TrajectoryCost::Evaluate: expected a " << dof << " x N (N >= 2) trajectory, "
        << "state_costs of size N and dt > 0; got " << trajectory.rows() << " x "
        << trajectory.cols() << ", state_costs " << state_costs.size() << ", dt " << dt;
    throw std::invalid_argument(msg.str());
  }
  const Eigen::Index n = trajectory.cols();
  const Eigen::VectorXd& lo = robot_->lower_limits();
  const Eigen::VectorXd& hi = robot_->upper_limits();
  const double wo = params_.obstacle_weight;
  const double wi = params_.interference_weight;
  CostBreakdown b;
  double penetration = 0.0;
  double occupancy = 0.0;
  WaypointTerms terms;
  constexpr int kBlock = CostWorkspace::kBlock;
  for (Eigen::Index t0 = 0; t0 < n; t0 += kBlock) {
    // The joint trigonometry of a block of waypoints in one pass, then FK and terms per waypoint.
    const int m = static_cast<int>(std::min<Eigen::Index>(kBlock, n - t0));
    for (int i = 0; i < m; ++i) {
      for (int j = 0; j < dof; ++j) ws.angles[i * dof + j] = trajectory(j, t0 + i);
    }
    RobotModel::SinCos(ws.angles.data(), ws.sin.data(), ws.cos.data(), m * dof);
    for (int i = 0; i < m; ++i) {
      const Eigen::Index t = t0 + i;
      bool within = true;
      for (int j = 0; j < dof; ++j) {
        const double v = trajectory(j, t);
        within = within && v >= lo[j] && v <= hi[j];  // false for NaN
      }
      if (!within) ++b.out_of_limit_waypoints;
      const size_t at = static_cast<size_t>(i) * static_cast<size_t>(dof);
      robot_->ForwardKinematicsFromSinCos(&ws.angles[at], &ws.sin[at], &ws.cos[at], ws.fk);
      SphereTerms(ws.fk, ws, nullptr, ws.gap_now.data(), &terms);
      PointTerms(ws, &terms);
      if (terms.collides) ++b.colliding_waypoints;
      b.max_penetration = std::max(b.max_penetration, terms.max_penetration);
      penetration += terms.penetration;
      occupancy += terms.occupancy;
      state_costs[t] = wo * terms.penetration + wi * terms.occupancy;
      if (t > 0) {
        // The segment that ends here, between the waypoints (in ws.fk_between; ws.fk keeps
        // this waypoint's frames).
        bool hit = false;
        const double segment =
            SegmentPenetration(trajectory.col(t - 1).data(), trajectory.col(t).data(), segments, ws,
                               &hit, &b.max_penetration);
        if (hit) ++b.colliding_segments;
        penetration += segment;
        state_costs[t] += wo * segment;
      }
      ws.gap_before = ws.gap_now;
      if (segments == SegmentCheck::kChords) {
        const int frames = robot_->num_frames();
        std::copy_n(ws.fk.R_WF.begin(), frames, ws.fk_before.R_WF.begin());
        std::copy_n(ws.fk.p_WF.begin(), frames, ws.fk_before.p_WF.begin());
      }
    }
  }
  // One pass over the segments: segment t joins waypoints t-1 and t, and the acceleration at t
  // is the difference of segments t+1 and t. Each segment's length is shared by the two
  // waypoints it joins, so that STOMP's per-waypoint credit sees a detour where it is made.
  double smooth = 0.0;
  double length = 0.0;
  const double inv_dt2 = 1.0 / (dt * dt);
  const double weight_dt = params_.smoothness_weight * dt;
  const double half_wl = 0.5 * params_.length_weight;
  const auto add_length = [&](Eigen::Index t, double squared) {
    const double segment = std::sqrt(squared);
    state_costs[t - 1] += half_wl * segment;
    state_costs[t] += half_wl * segment;
    length += segment;
  };
  for (Eigen::Index t = 1; t + 1 < n; ++t) {
    double acc2 = 0.0;
    double len2 = 0.0;
    for (int j = 0; j < dof; ++j) {
      const double back = trajectory(j, t) - trajectory(j, t - 1);
      const double a = (trajectory(j, t + 1) - trajectory(j, t) - back) * inv_dt2;
      len2 += back * back;
      acc2 += a * a;
    }
    const double s = weight_dt * acc2;
    state_costs[t] += s;
    smooth += s;
    if (half_wl > 0.0) add_length(t, len2);
  }
  if (half_wl > 0.0) {
    double len2 = 0.0;
    for (int j = 0; j < dof; ++j) {
      const double back = trajectory(j, n - 1) - trajectory(j, n - 2);
      len2 += back * back;
    }
    add_length(n - 1, len2);
  }
  b.obstacle = wo * penetration;
  b.interference = wi * occupancy;
  b.smoothness = smooth;
  b.length = params_.length_weight * length;
  b.total = b.obstacle + b.interference + b.smoothness + b.length;
  return b;
}

CostBreakdown TrajectoryCost::Evaluate(const Eigen::Ref<const Eigen::MatrixXd>& trajectory,
                                       double dt) const {
  CostWorkspace ws;
  Eigen::VectorXd state_costs(trajectory.cols());
  return Evaluate(trajectory, dt, ws, state_costs);
}

TrajectoryCheck TrajectoryCost::CheckTrajectory(const TimedTrajectory& trajectory,
                                                CostWorkspace& ws) const {
  const int dof = robot_->dof();
  if (trajectory.joints() != dof || trajectory.points() < 1) {
    std::ostringstream msg;
    msg << "CheckTrajectory: expected a trajectory of " << dof << " joints, got "
        << trajectory.joints() << " x " << trajectory.points();
    throw std::invalid_argument(msg.str());
  }
  TrajectoryCheck out;
  const Eigen::VectorXd& lo = robot_->lower_limits();
  const Eigen::VectorXd& hi = robot_->upper_limits();
  const SignedDistanceField& sdf = *sdf_;
  const std::vector<CollisionSphere>& spheres = robot_->spheres();
  Eigen::VectorXd q(dof);
  // The deepest sphere at the configuration in ws.fk, if any penetrates.
  const auto check = [&](double time) {
    ++out.samples;
    for (int j = 0; j < dof; ++j) {
      if (!(q[j] >= lo[j] && q[j] <= hi[j])) {
        std::ostringstream msg;
        msg << robot_->joint_names()[static_cast<size_t>(j)] << " = " << q[j]
            << " leaves its limits [" << lo[j] << ", " << hi[j] << "] at t = " << time << " s";
        out.valid = false;
        out.reason = msg.str();
        out.time = time;
        return false;
      }
    }
    robot_->ForwardKinematics(q, ws.fk);
    double depth = 0.0;
    int which = -1;
    for (size_t i = 0; i < spheres.size(); ++i) {
      const CollisionSphere& s = spheres[i];
      if (!s.check_static) continue;
      const Eigen::Vector3d c = ws.fk.R_WF[s.frame] * s.p_FC + ws.fk.p_WF[s.frame];
      const double d = sdf.Distance(c);
      if (d < s.radius && s.radius - d > depth) {
        depth = s.radius - d;
        which = static_cast<int>(i);
      }
    }
    if (which < 0) return true;
    const CollisionSphere& s = spheres[static_cast<size_t>(which)];
    std::ostringstream msg;
    msg << "sphere '" << s.name << "' of link '" << s.link << "' penetrates a static obstacle by "
        << depth << " m at t = " << time << " s";
    out.valid = false;
    out.reason = msg.str();
    out.time = time;
    out.penetration = depth;
    return false;
  };
  q = trajectory.positions.col(0);
  if (!check(0.0)) return out;
  // Per segment, joint j moves at most max|v_j| * h; the spheres then move at most the sum of
  // their levers times that.
  double lever_max[kMaxDof] = {};
  for (int f = 1; f < static_cast<int>(frames_.size()); ++f) {
    if (frames_[static_cast<size_t>(f)].sphere_radii.size() == 0) continue;
    for (int j = 0; j < f; ++j) {
      lever_max[j] =
          std::max(lever_max[j], frames_[static_cast<size_t>(f)].lever[static_cast<size_t>(j)]);
    }
  }
  for (int i = 0; i + 1 < trajectory.points(); ++i) {
    const double h = trajectory.times[i + 1] - trajectory.times[i];
    double travel = 0.0;
    for (int j = 0; j < dof; ++j) travel += lever_max[j] * trajectory.Bounds(i, j).max_abs_v * h;
    const int steps = std::max(1, static_cast<int>(std::ceil(travel / params_.max_sphere_step)));
    for (int k = 1; k <= steps; ++k) {
      const double time = trajectory.times[i] + h * k / steps;
      trajectory.Sample(time, q);
      if (!check(time)) return out;
    }
  }
  return out;
}

bool TrajectoryCost::IsValid(const Eigen::Ref<const Eigen::VectorXd>& q, CostWorkspace& ws) const {
  if (!robot_->WithinLimits(q)) return false;
  robot_->ForwardKinematics(q, ws.fk);
  WaypointTerms terms;
  ComputeTerms(ws, &terms);
  return !terms.collides;
}

}  // namespace foresight::planning
