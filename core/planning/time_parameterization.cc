#include "core/planning/time_parameterization.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace foresight::planning {
namespace {

// The cubic of one segment of one joint: p(s) = p0 + v0 s + c2 s^2 + c3 s^3, s in [0, h].
struct Cubic {
  double p0, v0, c2, c3, h;

  static Cubic Hermite(double p0, double p1, double v0, double v1, double h) {
    const double d = (p1 - p0) / h;
    return {p0, v0, (3.0 * d - 2.0 * v0 - v1) / h, (v0 + v1 - 2.0 * d) / (h * h), h};
  }
  [[nodiscard]] double P(double s) const { return p0 + s * (v0 + s * (c2 + s * c3)); }
  [[nodiscard]] double V(double s) const { return v0 + s * (2.0 * c2 + 3.0 * s * c3); }
  [[nodiscard]] double A(double s) const { return 2.0 * c2 + 6.0 * c3 * s; }
};

TimedTrajectory::SegmentBounds CubicBounds(const Cubic& c) {
  TimedTrajectory::SegmentBounds b;
  const double p1 = c.P(c.h);
  b.min_q = std::min(c.p0, p1);
  b.max_q = std::max(c.p0, p1);
  b.max_abs_v = std::max(std::abs(c.v0), std::abs(c.V(c.h)));
  b.max_abs_a = std::max(std::abs(c.A(0.0)), std::abs(c.A(c.h)));
  // Velocity extremum where the acceleration vanishes.
  if (c.c3 != 0.0) {
    const double s = -c.c2 / (3.0 * c.c3);
    if (s > 0.0 && s < c.h) b.max_abs_v = std::max(b.max_abs_v, std::abs(c.V(s)));
  }
  // Position extrema where the velocity vanishes: 3 c3 s^2 + 2 c2 s + v0 = 0.
  const auto consider = [&](double s) {
    if (!(s > 0.0 && s < c.h)) return;
    const double p = c.P(s);
    b.min_q = std::min(b.min_q, p);
    b.max_q = std::max(b.max_q, p);
  };
  const double qa = 3.0 * c.c3;
  const double qb = 2.0 * c.c2;
  if (std::abs(qa) < 1e-300) {
    if (qb != 0.0) consider(-c.v0 / qb);
  } else {
    const double disc = qb * qb - 4.0 * qa * c.v0;
    if (disc >= 0.0) {
      const double r = std::sqrt(disc);
      consider((-qb - r) / (2.0 * qa));
      consider((-qb + r) / (2.0 * qa));
    }
  }
  return b;
}

// Knot velocities of the C2 cubic spline through q at knot intervals h[0..n-2], with v(0) =
// v_start and v(end) = 0: at every interior knot i the two cubics meeting there have the same
// acceleration,
//   v[i-1] / h[i-1] + 2 (1 / h[i-1] + 1 / h[i]) v[i] + v[i+1] / h[i]
//     = 3 ((q[i] - q[i-1]) / h[i-1]^2 + (q[i+1] - q[i]) / h[i]^2),
// solved by the Thomas algorithm (diagonally dominant, so stable).
void SplineVelocities(const double* q, int n, const double* h, double v_start, double* v,
                      std::vector<double>& scratch) {
  v[0] = v_start;
  v[n - 1] = 0.0;
  const int m = n - 2;
  if (m <= 0) return;
  scratch.assign(static_cast<size_t>(m), 0.0);
  double* c = scratch.data();  // modified super-diagonal
  double prev_c = 0.0;
  double prev_d = 0.0;
  for (int k = 0; k < m; ++k) {
    const int i = k + 1;
    const double a = 1.0 / h[i - 1];  // sub-diagonal
    const double b = 2.0 * (1.0 / h[i - 1] + 1.0 / h[i]);
    const double up = 1.0 / h[i];  // super-diagonal
    double rhs = 3.0 * ((q[i] - q[i - 1]) * a * a + (q[i + 1] - q[i]) * up * up);
    if (i == 1) rhs -= a * v[0];
    if (i == n - 2) rhs -= up * v[n - 1];
    const double denom = b - (k == 0 ? 0.0 : a * prev_c);
    c[k] = up / denom;
    const double d = (rhs - (k == 0 ? 0.0 : a * prev_d)) / denom;
    v[i] = d;
    prev_c = c[k];
    prev_d = d;
  }
  for (int k = m - 2; k >= 0; --k) v[k + 1] -= c[k] * v[k + 2];
}

// Knot intervals from a speed profile along the polyline of the waypoints, parameterised by
// waypoint index s: at rate r (waypoints per second) through segment i joint j moves at
// |d_ij| r, so r is bounded there by min_j vmax_j / |d_ij|, and its change by a share of
// min_j amax_j / |d_ij| per unit of s. The rate starts at the robot's velocity projected on the
// first segment and ends at 0 (forward and backward passes: the profile of time-optimal path
// parameterisation without the path's curvature terms, which the spline check then covers), and
// is capped by a cruise rate so that the whole lasts `nominal` when the limits allow it.
std::vector<double> ProfileIntervals(const Eigen::Ref<const Eigen::MatrixXd>& waypoints,
                                     const Eigen::VectorXd& v0, const Eigen::VectorXd& vmax,
                                     const Eigen::VectorXd& amax, double nominal) {
  const int n = static_cast<int>(waypoints.cols());
  const int segments = n - 1;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  // The spline rounds the polyline's corners, which costs some acceleration: plan with a share.
  constexpr double kAccelerationShare = 0.7;
  std::vector<double> rate_max(static_cast<size_t>(segments), kInf);
  std::vector<double> accel_max(static_cast<size_t>(segments), kInf);
  double total_length = 0.0;
  for (int i = 0; i < segments; ++i) {
    const Eigen::VectorXd d = waypoints.col(i + 1) - waypoints.col(i);
    total_length += d.cwiseAbs().maxCoeff();
    for (Eigen::Index j = 0; j < d.size(); ++j) {
      const double a = std::abs(d[j]);
      if (a <= 0.0) continue;
      rate_max[static_cast<size_t>(i)] = std::min(rate_max[static_cast<size_t>(i)], vmax[j] / a);
      accel_max[static_cast<size_t>(i)] =
          std::min(accel_max[static_cast<size_t>(i)], kAccelerationShare * amax[j] / a);
    }
  }
  std::vector<double> h(static_cast<size_t>(segments), nominal / segments);
  if (!(total_length > 1e-12)) return h;  // no motion: uniform knots over the nominal time
  std::vector<double> limit(static_cast<size_t>(n), kInf);
  for (int i = 0; i < n; ++i) {
    if (i > 0) limit[static_cast<size_t>(i)] = rate_max[static_cast<size_t>(i - 1)];
    if (i < segments) {
      limit[static_cast<size_t>(i)] =
          std::min(limit[static_cast<size_t>(i)], rate_max[static_cast<size_t>(i)]);
    }
  }
  double start_rate = 0.0;
  {
    const Eigen::VectorXd d0 = waypoints.col(1) - waypoints.col(0);
    const double l2 = d0.squaredNorm();
    start_rate = l2 > 0.0 ? std::clamp(v0.dot(d0) / l2, 0.0, limit[0]) : 0.0;
  }
  std::vector<double> r(static_cast<size_t>(n));
  std::vector<double> out(static_cast<size_t>(segments));
  // Intervals of the profile capped at `cruise` into `out`; returns their sum.
  const auto profile = [&](double cruise) {
    r[0] = start_rate;
    for (int i = 1; i < n; ++i) {
      const double before = r[static_cast<size_t>(i - 1)];
      r[static_cast<size_t>(i)] =
          std::min({limit[static_cast<size_t>(i)], cruise,
                    std::sqrt(before * before + 2.0 * accel_max[static_cast<size_t>(i - 1)])});
    }
    r[static_cast<size_t>(n - 1)] = 0.0;
    for (int i = n - 2; i >= 1; --i) {
      const double after = r[static_cast<size_t>(i) + 1];
      r[static_cast<size_t>(i)] =
          std::min(r[static_cast<size_t>(i)],
                   std::sqrt(after * after + 2.0 * accel_max[static_cast<size_t>(i)]));
    }
    double total = 0.0;
    for (int i = 0; i < segments; ++i) {
      const double sum = r[static_cast<size_t>(i)] + r[static_cast<size_t>(i) + 1];
      // A segment without motion (an infinite rate) takes a small share of the time.
      double dt = sum > 0.0 && std::isfinite(sum) ? 2.0 / sum : 0.0;
      if (!(dt > 0.0)) dt = 1e-3 * nominal / segments;
      out[static_cast<size_t>(i)] = dt;
      total += dt;
    }
    return total;
  };
  if (!(profile(kInf) < nominal)) return out;
  // Slow the cruise down until the profile lasts the nominal time (the total falls as the cruise
  // rate grows), then scale the intervals to it exactly.
  double lo = 1e-9;
  double hi = 1.0;
  while (profile(hi) > nominal && hi < 1e12) hi *= 2.0;
  for (int iteration = 0; iteration < 60; ++iteration) {
    const double mid = std::sqrt(lo * hi);
    (profile(mid) > nominal ? lo : hi) = mid;
  }
  const double total = profile(hi);
  for (double& dt : out) dt *= nominal / total;
  return out;
}

void Check(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("TimeParameterize: " + what);
}

}  // namespace

void TimedTrajectory::Sample(double t, Eigen::Ref<Eigen::VectorXd> q, Eigen::VectorXd* v,
                             Eigen::VectorXd* a) const {
  const int n = points();
  const Eigen::Index dof = positions.rows();
  if (n == 0) return;
  if (n == 1 || !(t > 0.0) || t >= duration()) {
    const int k = (n == 1 || !(t > 0.0)) ? 0 : n - 1;
    q = positions.col(k);
    if (v) *v = velocities.col(k);
    if (a) *a = accelerations.col(k);
    return;
  }
  const double* begin = times.data();
  const int i =
      std::clamp(static_cast<int>(std::upper_bound(begin, begin + n, t) - begin) - 1, 0, n - 2);
  const double h = times[i + 1] - times[i];
  const double s = t - times[i];
  if (v && v->size() != dof) v->resize(dof);
  if (a && a->size() != dof) a->resize(dof);
  for (Eigen::Index j = 0; j < dof; ++j) {
    const Cubic c = Cubic::Hermite(positions(j, i), positions(j, i + 1), velocities(j, i),
                                   velocities(j, i + 1), h);
    q[j] = c.P(s);
    if (v) (*v)[j] = c.V(s);
    if (a) (*a)[j] = c.A(s);
  }
}

TimedTrajectory TimedTrajectory::Remainder(double t) const {
  TimedTrajectory out;
  const int n = points();
  if (n == 0) return out;
  int first = 0;  // the first point strictly after t
  while (first < n && times[first] <= t) ++first;
  const int kept = n - first;
  out.times.resize(kept + 1);
  out.positions.resize(positions.rows(), kept + 1);
  out.velocities.resize(positions.rows(), kept + 1);
  out.accelerations.resize(positions.rows(), kept + 1);
  Eigen::VectorXd q(positions.rows()), v(positions.rows()), a(positions.rows());
  Sample(t, q, &v, &a);
  if (kept == 0) v.setZero(), a.setZero();
  out.times[0] = 0.0;
  out.positions.col(0) = q;
  out.velocities.col(0) = v;
  out.accelerations.col(0) = a;
  for (int i = 0; i < kept; ++i) {
    out.times[i + 1] = times[first + i] - t;
    out.positions.col(i + 1) = positions.col(first + i);
    out.velocities.col(i + 1) = velocities.col(first + i);
    out.accelerations.col(i + 1) = accelerations.col(first + i);
  }
  return out;
}

TimedTrajectory::SegmentBounds TimedTrajectory::Bounds(int segment, int joint) const {
  return CubicBounds(Cubic::Hermite(positions(joint, segment), positions(joint, segment + 1),
                                    velocities(joint, segment), velocities(joint, segment + 1),
                                    times[segment + 1] - times[segment]));
}

TimingResult TimeParameterize(const Eigen::Ref<const Eigen::MatrixXd>& waypoints,
                              const Eigen::Ref<const Eigen::VectorXd>& v0, double nominal_duration,
                              const Eigen::Ref<const Eigen::VectorXd>& lower,
                              const Eigen::Ref<const Eigen::VectorXd>& upper,
                              const Eigen::Ref<const Eigen::VectorXd>& velocity_limit,
                              const Eigen::Ref<const Eigen::VectorXd>& acceleration_limit,
                              const TimingParams& params) {
  const Eigen::Index dof = waypoints.rows();
  const int n = static_cast<int>(waypoints.cols());
  Check(n >= 2 && dof >= 1, "need at least 2 waypoints of at least 1 joint");
  Check(v0.size() == dof && lower.size() == dof && upper.size() == dof &&
            velocity_limit.size() == dof && acceleration_limit.size() == dof,
        "size mismatch between waypoints, v0 and limits");
  Check(waypoints.allFinite() && v0.allFinite(), "waypoints and v0 must be finite");
  Check(nominal_duration > 0.0 && std::isfinite(nominal_duration), "duration must be positive");
  Check((velocity_limit.array() > 0.0).all() && velocity_limit.allFinite() &&
            (acceleration_limit.array() > 0.0).all() && acceleration_limit.allFinite(),
        "velocity and acceleration limits must be positive and finite");
  Check(params.velocity_scale > 0.0 && params.velocity_scale <= 1.0 &&
            params.acceleration_scale > 0.0 && params.acceleration_scale <= 1.0,
        "velocity_scale and acceleration_scale must be in (0, 1]");
  Check(params.max_stretch >= 1.0 && std::isfinite(params.max_stretch), "max_stretch must be >= 1");
  for (Eigen::Index j = 0; j < dof; ++j) Check(!(lower[j] > upper[j]), "lower > upper");

  const Eigen::VectorXd vmax = params.velocity_scale * velocity_limit;
  const Eigen::VectorXd amax = params.acceleration_scale * acceleration_limit;
  Eigen::VectorXd start_v = v0;
  for (Eigen::Index j = 0; j < dof; ++j) start_v[j] = std::clamp(start_v[j], -vmax[j], vmax[j]);

  TimingResult result;
  TimedTrajectory& out = result.trajectory;
  out.positions = waypoints;
  out.velocities.resize(dof, n);
  out.accelerations.resize(dof, n);
  out.times.resize(n);
  std::vector<double> knots(static_cast<size_t>(n));
  std::vector<double> vel(static_cast<size_t>(n));
  std::vector<double> scratch;

  const std::vector<double> base =
      ProfileIntervals(waypoints, start_v, vmax, amax, nominal_duration);
  double base_total = 0.0;
  for (const double dt : base) base_total += dt;
  std::vector<double> h(base.size());

  // Builds the spline with the profile's intervals stretched by `stretch` into `out`; returns the
  // worst limit ratio (> 1: a limit is broken; the square root of the acceleration ratio, which
  // scales like the velocity ratio under a stretch of time) and which joint and limit it is.
  const auto build = [&](double stretch, int* limiting_joint, std::string* limiting) {
    out.times[0] = 0.0;
    for (int i = 0; i + 1 < n; ++i) {
      h[static_cast<size_t>(i)] = stretch * base[static_cast<size_t>(i)];
      out.times[i + 1] = out.times[i] + h[static_cast<size_t>(i)];
    }
    double worst = 0.0;
    for (Eigen::Index j = 0; j < dof; ++j) {
      for (int i = 0; i < n; ++i) knots[static_cast<size_t>(i)] = waypoints(j, i);
      // Draw the interior knots inward while the spline leaves the position range (it can
      // overshoot a run of waypoints that STOMP clamped at a limit).
      const double half_range = 0.5 * (upper[j] - lower[j]);
      double margin = 0.0;
      double over = 0.0;
      for (int attempt = 0;; ++attempt) {
        SplineVelocities(knots.data(), n, h.data(), start_v[j], vel.data(), scratch);
        over = 0.0;
        for (int i = 0; i + 1 < n; ++i) {
          const size_t k = static_cast<size_t>(i);
          const TimedTrajectory::SegmentBounds b =
              CubicBounds(Cubic::Hermite(knots[k], knots[k + 1], vel[k], vel[k + 1], h[k]));
          over = std::max({over, lower[j] - b.min_q, b.max_q - upper[j]});
        }
        if (!(over > 0.0) || attempt == 16) break;
        margin = std::min(std::max(2.0 * margin, over), half_range);
        for (int i = 1; i + 1 < n; ++i) {
          double& k = knots[static_cast<size_t>(i)];
          k = std::clamp(k, lower[j] + margin, upper[j] - margin);
        }
      }
      if (over > 0.0 && 1.0 + over > worst) {
        worst = 1.0 + over;
        *limiting_joint = static_cast<int>(j);
        *limiting = "position";
      }
      for (int i = 0; i < n; ++i) {
        out.positions(j, i) = knots[static_cast<size_t>(i)];
        out.velocities(j, i) = vel[static_cast<size_t>(i)];
      }
      for (int i = 0; i + 1 < n; ++i) {
        const size_t k = static_cast<size_t>(i);
        const Cubic c = Cubic::Hermite(knots[k], knots[k + 1], vel[k], vel[k + 1], h[k]);
        out.accelerations(j, i) = c.A(0.0);
        if (i + 2 == n) out.accelerations(j, n - 1) = c.A(h[k]);
        const TimedTrajectory::SegmentBounds b = CubicBounds(c);
        const double rv = b.max_abs_v / vmax[j];
        const double ra = std::sqrt(b.max_abs_a / amax[j]);
        if (std::max(rv, ra) > worst) {
          worst = std::max(rv, ra);
          *limiting_joint = static_cast<int>(j);
          *limiting = rv >= ra ? "velocity" : "acceleration";
        }
      }
    }
    return worst;
  };

  // Stretch the profile until every limit holds on the spline, then close in on the shortest such
  // stretch to 1%. Velocities scale as 1/stretch and accelerations as 1/stretch^2 (except near
  // the start, where v0 is fixed), so the worst ratio is the stretch that nearly suffices.
  const double longest = params.max_stretch;
  double stretch = 1.0;
  double feasible = -1.0;
  double infeasible = -1.0;
  for (int iteration = 0; iteration < 64; ++iteration) {
    int joint = -1;
    std::string what;
    const double worst = build(stretch, &joint, &what);
    if (worst <= 1.0) {
      feasible = stretch;
      if (infeasible < 0.0 || feasible <= 1.01 * infeasible) break;
      stretch = 0.5 * (feasible + infeasible);
      continue;
    }
    infeasible = stretch;
    result.limiting_joint = joint;
    result.limiting = what;
    if (feasible > 0.0) {
      if (feasible <= 1.01 * infeasible) break;
      stretch = 0.5 * (feasible + infeasible);
    } else {
      if (stretch >= longest) break;
      stretch =
          std::min(longest, stretch * std::max(1.02, what == "position" ? 1.5 : 1.01 * worst));
    }
  }
  if (feasible > 0.0) {
    int joint = -1;
    std::string what;
    (void)build(feasible, &joint, &what);
    result.within_limits = true;
    if (infeasible < 0.0) {
      // The profile holds as it is: the nominal time or the profile's own limits set its length.
      const bool nominal = std::abs(base_total - nominal_duration) <= 1e-9 * nominal_duration;
      result.limiting_joint = -1;
      result.limiting = nominal ? "nominal" : "profile";
    }
  } else {
    result.within_limits = false;
  }
  result.stretch = out.duration() / nominal_duration;
  return result;
}

}  // namespace foresight::planning
