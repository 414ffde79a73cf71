#include "core/motion/human_model.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "core/common/demand.h"

namespace foresight::motion {
namespace {

constexpr double kMinStep = 0.002;  // m; below it a body would carry millions of points
constexpr std::size_t kMaxCachedSteps = 16;
// Centre of the Herakles head sphere in the zero-pose pelvis frame (models.md 2.3).
const Eigen::Vector3d kHeadCentre(0.0576, -0.0049, 0.6827);

std::string Vec(const Eigen::Vector3d& v) {
  std::ostringstream s;
  s << "(" << v.x() << ", " << v.y() << ", " << v.z() << ")";
  return s.str();
}

void CheckPositive(double value, const char* name) {
  if (!(std::isfinite(value) && value > 0.0)) {
    throw std::invalid_argument(std::string("HumanModelParams: ") + name + " = " +
                                std::to_string(value) + " must be finite and > 0");
  }
}

void CheckFinite(const Eigen::Vector3d& v, const char* name) {
  if (!v.allFinite()) {
    throw std::invalid_argument(std::string("HumanModelParams: ") + name + " = " + Vec(v) +
                                " is not finite");
  }
}

void CheckConfiguration(const Eigen::Ref<const Eigen::VectorXd>& q) {
  if (q.size() != kHumanDof) {
    throw std::invalid_argument("HumanModel: configuration has " + std::to_string(q.size()) +
                                " entries, expected " + std::to_string(kHumanDof));
  }
  for (int i = 0; i < kHumanDof; ++i) {
    if (!std::isfinite(q(i))) {
      std::ostringstream s;
      s << "HumanModel: configuration entry " << i << " (" << HumanDofNames()[i] << ") = " << q(i)
        << " is not finite";
      throw std::invalid_argument(s.str());
    }
  }
}

// An orthonormal frame whose third column is `axis` (any unit vector; z when axis is zero).
Eigen::Matrix3d FrameAlong(const Eigen::Vector3d& axis) {
  const double n = axis.norm();
  const Eigen::Vector3d ez = n > 1e-12 ? Eigen::Vector3d(axis / n) : Eigen::Vector3d::UnitZ();
  // Reference: the coordinate axis least aligned with ez, so e1 is well conditioned.
  Eigen::Vector3d ref = Eigen::Vector3d::UnitX();
  if (std::abs(ez.y()) < std::abs(ez(0)) && std::abs(ez.y()) <= std::abs(ez.z())) {
    ref = Eigen::Vector3d::UnitY();
  } else if (std::abs(ez.z()) < std::abs(ez(0)) && std::abs(ez.z()) < std::abs(ez.y())) {
    ref = Eigen::Vector3d::UnitZ();
  }
  const Eigen::Vector3d e1 = (ref - ref.dot(ez) * ez).normalized();
  const Eigen::Vector3d e2 = ez.cross(e1);
  Eigen::Matrix3d R;
  R.col(0) = e1;
  R.col(1) = e2;
  R.col(2) = ez;
  return R;
}

int CountFor(double length, double step) {
  return std::max(1, static_cast<int>(std::ceil(length / step - 1e-9)));
}

}  // namespace

HumanModel::HumanModel(const HumanModelParams& params)
    : params_(params), cache_(std::make_shared<LayoutCache>()) {
  const HumanModelParams& p = params_;
  CheckFinite(p.p_PL, "p_PL");
  CheckFinite(p.p_PN, "p_PN");
  CheckFinite(p.p_PS, "p_PS");
  CheckFinite(p.p_PE, "p_PE");
  CheckFinite(p.p_PW, "p_PW");
  CheckFinite(p.p_PH, "p_PH");
  CheckPositive(p.palm_length, "palm_length");
  CheckPositive(p.hand_length, "hand_length");
  CheckPositive(p.pelvis_radius, "pelvis_radius");
  CheckPositive(p.torso_radius, "torso_radius");
  CheckPositive(p.chest_radius, "chest_radius");
  CheckPositive(p.neck_radius, "neck_radius");
  CheckPositive(p.head_radius, "head_radius");
  CheckPositive(p.upper_arm_radius, "upper_arm_radius");
  CheckPositive(p.forearm_radius, "forearm_radius");
  CheckPositive(p.hand_radius, "hand_radius");
  if (!std::isfinite(p.left_shoulder_down) || !std::isfinite(p.left_elbow_flexion) ||
      !std::isfinite(p.left_arm_trans) || !std::isfinite(p.sampling_arm_trans_max) ||
      p.sampling_arm_trans_max < 0.0) {
    throw std::invalid_argument(
        "HumanModelParams: left_shoulder_down, left_elbow_flexion, left_arm_trans must be "
        "finite and sampling_arm_trans_max finite and >= 0 (got " +
        std::to_string(p.left_shoulder_down) + ", " + std::to_string(p.left_elbow_flexion) + ", " +
        std::to_string(p.left_arm_trans) + ", " + std::to_string(p.sampling_arm_trans_max) + ")");
  }
  const double upper_arm = (p.p_PE - p.p_PS).norm();
  const double forearm = (p.p_PW - p.p_PE).norm();
  if (upper_arm < 1e-3 || forearm < 1e-3 || upper_arm + p.left_arm_trans < 1e-3) {
    throw std::invalid_argument("HumanModelParams: shoulder " + Vec(p.p_PS) + ", elbow " +
                                Vec(p.p_PE) + " and wrist " + Vec(p.p_PW) +
                                " must be at least 1 mm apart (also with left_arm_trans " +
                                std::to_string(p.left_arm_trans) + ")");
  }
  if (p.palm_length >= p.hand_length) {
    throw std::invalid_argument("HumanModelParams: palm_length " + std::to_string(p.palm_length) +
                                " must be below hand_length " + std::to_string(p.hand_length));
  }
  if (p.hand_length <= p.hand_radius) {
    throw std::invalid_argument("HumanModelParams: hand_length " + std::to_string(p.hand_length) +
                                " must exceed hand_radius " + std::to_string(p.hand_radius));
  }
  u_arm_ = (p.p_PE - p.p_PS) / upper_arm;
  u_forearm_ = (p.p_PW - p.p_PE) / forearm;

  auto add = [this](Body body, const Eigen::Vector3d& a, const Eigen::Vector3d& b, double r,
                    bool stretches) {
    BodyCapsule c;
    c.body = body;
    c.a_B = a;
    c.b_B = b;
    c.radius = r;
    c.stretches = stretches;
    c.R_BC = FrameAlong(b - a);
    c.sampling_length = (b - a).norm();
    body_capsules_.push_back(c);
  };
  // Trunk: fits of the Herakles primitives (models.md 2.3). The lateral segments keep the
  // primitives' outer lateral extent whatever the radius.
  auto lateral = [&](Body body, const Eigen::Vector3d& centre, double half_width, double r) {
    const double half = std::max(0.0, half_width - r);
    add(body, centre - half * Eigen::Vector3d::UnitY(), centre + half * Eigen::Vector3d::UnitY(), r,
        false);
  };
  lateral(Body::kPelvis, Eigen::Vector3d(0.0276, -0.0031, -0.0373), 0.1819, p.pelvis_radius);
  lateral(Body::kTorso, Eigen::Vector3d(0.0265, -0.0029, 0.2428), 0.203, p.torso_radius);
  lateral(Body::kTorso, Eigen::Vector3d(0.0106, -0.0044, 0.4474), 0.2015, p.chest_radius);
  add(Body::kTorso, Eigen::Vector3d(0.0138, -0.0044, 0.50), Eigen::Vector3d(0.0138, -0.0044, 0.58),
      p.neck_radius, false);
  add(Body::kTorso, kHeadCentre, kHeadCentre, p.head_radius, false);
  // Right arm. The upper arm runs shoulder -> elbow; stretching, its far end follows rArmTrans.
  add(Body::kUpperArm, p.p_PS, p.p_PE, p.upper_arm_radius, p.stretch_upper_arm);
  if (p.stretch_upper_arm) {
    body_capsules_.back().sampling_length = upper_arm + p.sampling_arm_trans_max;
  }
  add(Body::kForearm, p.p_PE, p.p_PW, p.forearm_radius, false);
  add(Body::kForearm, p.p_PW, p.p_PW + (p.hand_length - p.hand_radius) * u_forearm_, p.hand_radius,
      false);
  // Left arm at rest: the mirror of the right shoulder, the arm lowered by left_shoulder_down
  // from the T-pose and the forearm flexed forward.
  const Eigen::Vector3d s_left(p.p_PS.x(), -p.p_PS.y(), p.p_PS.z());
  const Eigen::Vector3d u_left(0.0, std::cos(p.left_shoulder_down),
                               -std::sin(p.left_shoulder_down));
  const Eigen::Vector3d f_left = std::cos(p.left_elbow_flexion) * u_left +
                                 std::sin(p.left_elbow_flexion) * Eigen::Vector3d::UnitX();
  const Eigen::Vector3d e_left = s_left + (upper_arm + p.left_arm_trans) * u_left;
  const Eigen::Vector3d w_left = e_left + forearm * f_left;
  add(Body::kTorso, s_left, e_left, p.upper_arm_radius, false);
  add(Body::kTorso, e_left, w_left, p.forearm_radius, false);
  add(Body::kTorso, w_left, w_left + (p.hand_length - p.hand_radius) * f_left, p.hand_radius,
      false);
  FORESIGHT_DEMAND(body_capsules_.size() == CapsuleNames().size());
}

const std::vector<std::string>& HumanModel::JointNames() {
  static const std::vector<std::string> kNames = {
      "pelvis", "lumbar", "neck", "right_shoulder", "right_elbow", "right_wrist", "right_hand"};
  return kNames;
}

const std::vector<std::string>& HumanModel::CapsuleNames() {
  static const std::vector<std::string> kNames = {"pelvis",        "lower_torso", "chest",
                                                  "neck",          "head",        "right_upper_arm",
                                                  "right_forearm", "right_hand",  "left_upper_arm",
                                                  "left_forearm",  "left_hand"};
  return kNames;
}

HumanModel::BodyPoses HumanModel::ComputePoses(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  CheckConfiguration(q);
  const HumanModelParams& p = params_;
  auto dof = [&q](HumanDof d) { return q(static_cast<int>(d)); };
  auto about = [](const Eigen::Vector3d& point, const Eigen::Matrix3d& R) {
    Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
    X.linear() = R;
    X.translation() = point - R * point;
    return X;
  };
  BodyPoses poses;
  poses.X_WP = Eigen::Isometry3d::Identity();
  poses.X_WP.translation() = Eigen::Vector3d(
      dof(HumanDof::kPelvisTransX), dof(HumanDof::kPelvisTransY), dof(HumanDof::kPelvisTransZ));
  poses.X_WP.linear() =
      Eigen::AngleAxisd(dof(HumanDof::kPelvisRotZ), Eigen::Vector3d::UnitZ()).toRotationMatrix();

  const Eigen::Matrix3d R_torso =
      (Eigen::AngleAxisd(dof(HumanDof::kTorsoX), Eigen::Vector3d::UnitX()) *
       Eigen::AngleAxisd(dof(HumanDof::kTorsoY), Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(dof(HumanDof::kTorsoZ), Eigen::Vector3d::UnitZ()))
          .toRotationMatrix();
  poses.X_WT = poses.X_WP * about(p.p_PL, R_torso);

  const Eigen::Matrix3d R_shoulder =
      (Eigen::AngleAxisd(dof(HumanDof::kShoulderX), Eigen::Vector3d::UnitX()) *
       Eigen::AngleAxisd(dof(HumanDof::kShoulderZ), Eigen::Vector3d::UnitZ()) *
       Eigen::AngleAxisd(dof(HumanDof::kShoulderY), -Eigen::Vector3d::UnitY()))
          .toRotationMatrix();
  poses.X_WU = poses.X_WT * about(p.p_PS, R_shoulder);

  poses.arm_trans = dof(HumanDof::kArmTrans);
  const Eigen::Matrix3d R_elbow =
      Eigen::AngleAxisd(dof(HumanDof::kElbowZ), Eigen::Vector3d::UnitZ()).toRotationMatrix();
  Eigen::Isometry3d X_UF = about(p.p_PE, R_elbow);
  X_UF.translation() += poses.arm_trans * u_arm_;
  poses.X_WF = poses.X_WU * X_UF;
  return poses;
}

const Eigen::Isometry3d& HumanModel::PoseOf(const BodyPoses& poses, Body body) const {
  switch (body) {
    case Body::kPelvis:
      return poses.X_WP;
    case Body::kTorso:
      return poses.X_WT;
    case Body::kUpperArm:
      return poses.X_WU;
    case Body::kForearm:
      return poses.X_WF;
  }
  FORESIGHT_DEMAND(false);
  return poses.X_WP;
}

std::vector<Eigen::Vector3d> HumanModel::JointPositions(
    const Eigen::Ref<const Eigen::VectorXd>& q) const {
  const BodyPoses poses = ComputePoses(q);
  const HumanModelParams& p = params_;
  return {poses.X_WP.translation(),
          poses.X_WT * p.p_PL,
          poses.X_WT * p.p_PN,
          poses.X_WU * p.p_PS,
          poses.X_WF * p.p_PE,
          poses.X_WF * p.p_PW,
          poses.X_WF * Eigen::Vector3d(p.p_PW + p.hand_length * u_forearm_)};
}

Eigen::Vector3d HumanModel::HandPosition(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  const BodyPoses poses = ComputePoses(q);
  return poses.X_WF * Eigen::Vector3d(params_.p_PW + params_.hand_length * u_forearm_);
}

const std::vector<std::string>& HumanModel::LandmarkNames() {
  static const std::vector<std::string> kNames = {
      "pelvis",        "mid_hip",        "right_hip",     "left_hip",    "lumbar",
      "chest",         "neck_base",      "neck",          "head",        "right_clavicle",
      "left_clavicle", "right_shoulder", "left_shoulder", "right_elbow", "right_wrist",
      "right_palm",    "right_hand"};
  return kNames;
}

int HumanModel::LandmarkIndex(std::string_view name) {
  const std::vector<std::string>& names = LandmarkNames();
  const auto it = std::find(names.begin(), names.end(), name);
  return it == names.end() ? -1 : static_cast<int>(it - names.begin());
}

BodyPoint HumanModel::Landmark(std::string_view name) const {
  const HumanModelParams& p = params_;
  auto mirror = [](const Eigen::Vector3d& v) { return Eigen::Vector3d(v.x(), -v.y(), v.z()); };
  const Eigen::Vector3d neck_base(p.p_PS.x(), 0.0, p.p_PS.z());
  switch (LandmarkIndex(name)) {
    case 0:  // pelvis: the free-flyer's origin, the point PelvisTransX/Y/Z place
      return {Body::kPelvis, Eigen::Vector3d::Zero()};
    case 1:  // mid_hip: between the hip joint centres
      return {Body::kPelvis, Eigen::Vector3d(p.p_PH.x(), 0.0, p.p_PH.z())};
    case 2:
      return {Body::kPelvis, p.p_PH};
    case 3:
      return {Body::kPelvis, mirror(p.p_PH)};
    case 4:  // lumbar: the point the torso turns about
      return {Body::kTorso, p.p_PL};
    case 5:  // chest: halfway up the spine from the lumbar joint to the shoulder line
      return {Body::kTorso, 0.5 * (p.p_PL + neck_base)};
    case 6:  // neck_base: between the shoulder joints
      return {Body::kTorso, neck_base};
    case 7:  // neck: the head's joint
      return {Body::kTorso, p.p_PN};
    case 8:  // head: the head sphere's centre
      return {Body::kTorso, kHeadCentre};
    case 9:
      return {Body::kTorso, 0.5 * (neck_base + p.p_PS)};
    case 10:
      return {Body::kTorso, 0.5 * (neck_base + mirror(p.p_PS))};
    case 11:
      return {Body::kTorso, p.p_PS};
    case 12:
      return {Body::kTorso, mirror(p.p_PS)};
    case 13:  // the elbow sits on the forearm: rArmTrans moves it
      return {Body::kForearm, p.p_PE};
    case 14:
      return {Body::kForearm, p.p_PW};
    case 15:
      return {Body::kForearm, Eigen::Vector3d(p.p_PW + p.palm_length * u_forearm_)};
    case 16:  // right_hand: the hand tip, as JointPositions and HandPosition
      return {Body::kForearm, Eigen::Vector3d(p.p_PW + p.hand_length * u_forearm_)};
    default:
      break;
  }
  std::string known;
  for (const std::string& n : LandmarkNames()) known += (known.empty() ? "" : ", ") + n;
  throw std::invalid_argument("HumanModel: unknown landmark '" + std::string(name) +
                              "' (known: " + known + ")");
}

void HumanModel::PointPositions(const Eigen::Ref<const Eigen::VectorXd>& q, double scale,
                                const std::vector<BodyPoint>& points,
                                Eigen::Ref<Eigen::Matrix3Xd> p_W) const {
  Points(q, scale, points, &p_W, nullptr);
}

void HumanModel::PointJacobian(const Eigen::Ref<const Eigen::VectorXd>& q, double scale,
                               const std::vector<BodyPoint>& points,
                               Eigen::Ref<Eigen::Matrix3Xd> p_W,
                               Eigen::Ref<Eigen::MatrixXd> J_W) const {
  Points(q, scale, points, &p_W, &J_W);
}

void HumanModel::Points(const Eigen::Ref<const Eigen::VectorXd>& q, double scale,
                        const std::vector<BodyPoint>& points, Eigen::Ref<Eigen::Matrix3Xd>* p_W,
                        Eigen::Ref<Eigen::MatrixXd>* J_W) const {
  if (!(std::isfinite(scale) && scale > 0.0)) {
    throw std::invalid_argument("HumanModel::PointPositions: scale " + std::to_string(scale) +
                                " must be finite and > 0");
  }
  const Eigen::Index n = static_cast<Eigen::Index>(points.size());
  if (p_W->cols() != n || (J_W != nullptr && (J_W->rows() != 3 * n || J_W->cols() != kHumanDof))) {
    throw std::invalid_argument("HumanModel::PointPositions: outputs are not shaped for " +
                                std::to_string(n) + " points");
  }
  const BodyPoses poses = ComputePoses(q);
  const Eigen::Vector3d t = poses.X_WP.translation();
  // Unscaled world positions first: the Jacobian's lever arms are taken from them.
  for (Eigen::Index i = 0; i < n; ++i) {
    const BodyPoint& b = points[static_cast<std::size_t>(i)];
    p_W->col(i) = PoseOf(poses, b.body) * b.p_B;
  }
  if (J_W != nullptr) {
    J_W->setZero();
    auto dof = [&q](HumanDof d) { return q(static_cast<int>(d)); };
    // World axes of the revolute DoFs, each after the rotations before it in the chain.
    const Eigen::Matrix3d& R_P = poses.X_WP.linear();
    const Eigen::Matrix3d R_PX =
        R_P * Eigen::AngleAxisd(dof(HumanDof::kTorsoX), Eigen::Vector3d::UnitX());
    const Eigen::Matrix3d R_PXY =
        R_PX * Eigen::AngleAxisd(dof(HumanDof::kTorsoY), Eigen::Vector3d::UnitY());
    const Eigen::Matrix3d& R_T = poses.X_WT.linear();
    const Eigen::Matrix3d R_TX =
        R_T * Eigen::AngleAxisd(dof(HumanDof::kShoulderX), Eigen::Vector3d::UnitX());
    const Eigen::Matrix3d R_TXZ =
        R_TX * Eigen::AngleAxisd(dof(HumanDof::kShoulderZ), Eigen::Vector3d::UnitZ());
    const Eigen::Matrix3d& R_U = poses.X_WU.linear();
    const Eigen::Vector3d axes[] = {Eigen::Vector3d::UnitZ(),
                                    R_P.col(0),
                                    R_PX.col(1),
                                    R_PXY.col(2),
                                    R_T.col(0),
                                    R_TX.col(2),
                                    Eigen::Vector3d(-R_TXZ.col(1)),
                                    R_U.col(2)};
    const int axis_dof[] = {
        static_cast<int>(HumanDof::kPelvisRotZ), static_cast<int>(HumanDof::kTorsoX),
        static_cast<int>(HumanDof::kTorsoY),     static_cast<int>(HumanDof::kTorsoZ),
        static_cast<int>(HumanDof::kShoulderX),  static_cast<int>(HumanDof::kShoulderZ),
        static_cast<int>(HumanDof::kShoulderY),  static_cast<int>(HumanDof::kElbowZ)};
    const Eigen::Vector3d c_L = poses.X_WP * params_.p_PL;
    const Eigen::Vector3d c_S = poses.X_WT * params_.p_PS;
    const Eigen::Vector3d c_E = poses.X_WF * params_.p_PE;
    const Eigen::Vector3d centres[] = {t, c_L, c_L, c_L, c_S, c_S, c_S, c_E};
    // How many of the revolute axes above move a point on each body (they are chain ordered).
    auto axes_moving = [](Body body) {
      switch (body) {
        case Body::kPelvis:
          return 1;
        case Body::kTorso:
          return 4;
        case Body::kUpperArm:
          return 7;
        case Body::kForearm:
          return 8;
      }
      return 0;
    };
    const Eigen::Vector3d u_W = scale * (R_U * u_arm_);
    for (Eigen::Index i = 0; i < n; ++i) {
      const BodyPoint& b = points[static_cast<std::size_t>(i)];
      auto rows = J_W->middleRows<3>(3 * i);
      rows.leftCols<3>().setIdentity();
      const Eigen::Vector3d p = p_W->col(i);
      for (int k = 0; k < axes_moving(b.body); ++k) {
        rows.col(axis_dof[k]) = scale * axes[k].cross(p - centres[k]);
      }
      if (b.body == Body::kForearm) rows.col(static_cast<int>(HumanDof::kArmTrans)) = u_W;
    }
  }
  if (scale != 1.0) {
    p_W->colwise() -= t;
    *p_W *= scale;
    p_W->colwise() += t;
  }
}

std::vector<Capsule> HumanModel::Capsules(const Eigen::Ref<const Eigen::VectorXd>& q) const {
  const BodyPoses poses = ComputePoses(q);
  std::vector<Capsule> out;
  out.reserve(body_capsules_.size());
  for (const BodyCapsule& c : body_capsules_) {
    const Eigen::Isometry3d& X = PoseOf(poses, c.body);
    Capsule w;
    w.a = X * c.a_B;
    w.b = X *
          Eigen::Vector3d(c.stretches ? Eigen::Vector3d(c.b_B + poses.arm_trans * u_arm_) : c.b_B);
    w.radius = c.radius;
    out.push_back(w);
  }
  return out;
}

std::shared_ptr<const HumanModel::SurfaceLayout> HumanModel::BuildLayout(double step) const {
  auto layout = std::make_shared<SurfaceLayout>();
  for (const BodyCapsule& c : body_capsules_) {
    const double r = c.radius;
    std::vector<Eigen::Vector4d> pts;
    auto ring = [&](double s, double theta, double z_sign, int index) {
      const double ring_radius = r * std::sin(theta);
      const int n = ring_radius > 1e-12 ? CountFor(2.0 * M_PI * ring_radius, step) : 1;
      // Alternate rings are turned by half a spacing so neighbours interleave.
      const double phase = (index % 2) * M_PI / n;
      for (int j = 0; j < n; ++j) {
        const double phi = phase + 2.0 * M_PI * j / n;
        pts.emplace_back(s, ring_radius * std::cos(phi), ring_radius * std::sin(phi),
                         z_sign * r * std::cos(theta));
      }
    };
    const int n_lat = CountFor(0.5 * M_PI * r, step);
    // Cap at a (pole first), cylinder rings from a to b, cap at b (equator side first).
    for (int k = 0; k < n_lat; ++k) ring(0.0, 0.5 * M_PI * k / n_lat, -1.0, k);
    const bool sphere = c.sampling_length < 1e-9;
    const int n_axial = sphere ? 0 : CountFor(c.sampling_length, step);
    for (int i = 0; i <= n_axial; ++i) {
      ring(sphere ? 0.0 : static_cast<double>(i) / n_axial, 0.5 * M_PI, 1.0, n_lat + i);
    }
    for (int k = n_lat - 1; k >= 0; --k) {
      ring(1.0, 0.5 * M_PI * k / n_lat, 1.0, n_lat + n_axial + (n_lat - k));
    }
    CapsuleLayout cl;
    cl.coeffs.resize(4, static_cast<Eigen::Index>(pts.size()));
    for (std::size_t i = 0; i < pts.size(); ++i)
      cl.coeffs.col(static_cast<Eigen::Index>(i)) = pts[i];
    layout->total_points += static_cast<int>(pts.size());
    layout->capsules.push_back(std::move(cl));
  }
  return layout;
}

std::shared_ptr<const HumanModel::SurfaceLayout> HumanModel::LayoutFor(double step) const {
  if (!std::isfinite(step) || step < kMinStep) {
    throw std::invalid_argument("HumanModel::SurfacePoints: step " + std::to_string(step) +
                                " m must be finite and >= " + std::to_string(kMinStep));
  }
  {
    std::lock_guard<std::mutex> lock(cache_->mutex);
    auto it = cache_->by_step.find(step);
    if (it != cache_->by_step.end()) return it->second;
  }
  std::shared_ptr<const SurfaceLayout> layout = BuildLayout(step);
  std::lock_guard<std::mutex> lock(cache_->mutex);
  if (cache_->by_step.size() < kMaxCachedSteps) cache_->by_step.emplace(step, layout);
  return layout;
}

int HumanModel::SurfacePointCount(double step) const { return LayoutFor(step)->total_points; }

std::vector<int> HumanModel::SurfacePointsPerCapsule(double step) const {
  const std::shared_ptr<const SurfaceLayout> layout = LayoutFor(step);
  std::vector<int> counts;
  counts.reserve(layout->capsules.size());
  for (const CapsuleLayout& c : layout->capsules)
    counts.push_back(static_cast<int>(c.coeffs.cols()));
  return counts;
}

Eigen::Matrix3Xd HumanModel::SurfacePoints(const Eigen::Ref<const Eigen::VectorXd>& q,
                                           double step) const {
  const BodyPoses poses = ComputePoses(q);
  const std::shared_ptr<const SurfaceLayout> layout = LayoutFor(step);
  Eigen::Matrix3Xd points(3, layout->total_points);
  Eigen::Index col = 0;
  for (std::size_t i = 0; i < body_capsules_.size(); ++i) {
    const BodyCapsule& c = body_capsules_[i];
    const Eigen::Matrix4Xd& coeffs = layout->capsules[i].coeffs;
    const Eigen::Isometry3d& X = PoseOf(poses, c.body);
    const Eigen::Vector3d b_B =
        c.stretches ? Eigen::Vector3d(c.b_B + poses.arm_trans * u_arm_) : c.b_B;
    // Columns: the segment (a -> b) and the capsule frame, all in the world.
    Eigen::Matrix<double, 3, 4> M;
    M.col(0) = X.linear() * (b_B - c.a_B);
    M.rightCols<3>() = X.linear() * c.R_BC;
    const Eigen::Vector3d a_W = X * c.a_B;
    points.middleCols(col, coeffs.cols()).noalias() = M * coeffs;
    points.middleCols(col, coeffs.cols()).colwise() += a_W;
    col += coeffs.cols();
  }
  FORESIGHT_DEMAND(col == points.cols());
  return points;
}

}  // namespace foresight::motion
