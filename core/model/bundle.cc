#include "core/model/bundle.h"

#include <fcntl.h>
#include <stdio.h>
#include <unistd.h>
#include <zlib.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

namespace foresight::model {
namespace {

using nlohmann::json;

constexpr char kMagic[8] = {'F', 'S', 'B', 'U', 'N', 'D', 'L', 'E'};
constexpr size_t kHeaderSize = 8 + 4 + 8 + 4;

static_assert(sizeof(double) == 8, "bundle stores IEEE-754 doubles");

void PutU32(std::string* out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
void PutU64(std::string* out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
uint64_t GetLE(const std::string& s, size_t pos, int bytes) {
  uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= uint64_t{static_cast<unsigned char>(s[pos + i])} << (8 * i);
  return v;
}

uint32_t Crc32(const std::string& bytes, size_t offset) {
  uLong crc = crc32(0L, Z_NULL, 0);
  const auto* p = reinterpret_cast<const Bytef*>(bytes.data() + offset);
  size_t left = bytes.size() - offset;
  while (left > 0) {
    const uInt chunk = static_cast<uInt>(std::min<size_t>(left, 1u << 30));
    crc = crc32(crc, p, chunk);
    p += chunk;
    left -= chunk;
  }
  return static_cast<uint32_t>(crc);
}

// Matrices travel as {rows, cols, data: column-major little-endian doubles}.
json MatrixToJson(const Eigen::MatrixXd& m) {
  std::vector<uint8_t> bytes(static_cast<size_t>(m.size()) * sizeof(double));
  if (!bytes.empty()) std::memcpy(bytes.data(), m.data(), bytes.size());
  return json{{"rows", m.rows()}, {"cols", m.cols()}, {"data", json::binary(std::move(bytes))}};
}

// Field access with messages that name the path of the offending field.
class Reader {
 public:
  Reader(const json& j, std::string path) : j_(j), path_(std::move(path)) {}

  // Every number of a bundle is a length, an angle, a probability, a (co)variance or a statistic
  // of them: none comes near this, and values beyond it overflow the squared distances of the
  // classifier (one GMM mean of 1e200 makes every class score -inf).
  static constexpr double kMaxMagnitude = 1e12;

  Reader At(const std::string& key) const {
    if (!j_.is_object() || !j_.contains(key)) Fail("missing field '" + key + "'");
    return Reader(j_.at(key), path_ + "." + key);
  }
  bool Has(const std::string& key) const { return j_.is_object() && j_.contains(key); }
  Reader At(size_t i) const {
    if (!j_.is_array() || i >= j_.size()) Fail("missing element " + std::to_string(i));
    return Reader(j_.at(i), path_ + "[" + std::to_string(i) + "]");
  }
  size_t ArraySize() const {
    if (!j_.is_array()) Fail("expected an array");
    return j_.size();
  }
  std::string String() const {
    if (!j_.is_string()) Fail("expected a string");
    return j_.get<std::string>();
  }
  bool Bool() const {
    if (!j_.is_boolean()) Fail("expected a boolean");
    return j_.get<bool>();
  }
  double Number() const {
    if (!j_.is_number()) Fail("expected a number");
    const double v = j_.get<double>();
    if (!std::isfinite(v)) Fail("non-finite number");
    if (std::abs(v) > kMaxMagnitude) Fail("number beyond +-1e12");
    return v;
  }
  int64_t Integer(int64_t lo, int64_t hi) const {
    if (!j_.is_number_integer()) Fail("expected an integer");
    const int64_t v = j_.get<int64_t>();
    if (v < lo || v > hi) {
      Fail("value " + std::to_string(v) + " outside [" + std::to_string(lo) + ", " +
           std::to_string(hi) + "]");
    }
    return v;
  }
  uint64_t Unsigned() const {
    if (!j_.is_number_unsigned() && !(j_.is_number_integer() && j_.get<int64_t>() >= 0)) {
      Fail("expected a non-negative integer");
    }
    return j_.get<uint64_t>();
  }
  Eigen::MatrixXd Matrix(int64_t rows = -1, int64_t cols = -1) const {
    const int64_t r = At("rows").Integer(0, 1 << 20);
    const int64_t c = At("cols").Integer(0, 1 << 24);
    if ((rows >= 0 && r != rows) || (cols >= 0 && c != cols)) {
      Fail("matrix is " + std::to_string(r) + " x " + std::to_string(c) + ", expected " +
           std::to_string(rows) + " x " + std::to_string(cols));
    }
    const Reader data = At("data");
    if (!data.j_.is_binary()) data.Fail("expected binary data");
    const auto& bytes = data.j_.get_binary();
    if (bytes.size() != static_cast<size_t>(r * c) * sizeof(double)) {
      data.Fail("holds " + std::to_string(bytes.size()) + " bytes for a " + std::to_string(r) +
                " x " + std::to_string(c) + " matrix");
    }
    Eigen::MatrixXd m(r, c);
    if (!bytes.empty()) std::memcpy(m.data(), bytes.data(), bytes.size());
    if (!m.allFinite()) Fail("matrix holds non-finite values");
    if (m.size() > 0 && m.cwiseAbs().maxCoeff() > kMaxMagnitude) {
      Fail("matrix holds a value beyond +-1e12");
    }
    return m;
  }
  std::vector<int64_t> Indices() const {
    if (!j_.is_binary()) Fail("expected binary index data");
    const auto& bytes = j_.get_binary();
    if (bytes.size() % 4 != 0) Fail("index data length not a multiple of 4");
    std::vector<int64_t> out(bytes.size() / 4);
    for (size_t i = 0; i < out.size(); ++i) {
      uint32_t v = 0;
      for (int b = 0; b < 4; ++b) v |= uint32_t{bytes[4 * i + b]} << (8 * b);
      out[i] = v;
    }
    return out;
  }
  [[noreturn]] void Fail(const std::string& what) const {
    throw std::invalid_argument("field " + path_ + ": " + what);
  }

 private:
  const json& j_;
  std::string path_;
};

json Vec3(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }
Eigen::Vector3d ReadVec3(const Reader& r) {
  if (r.ArraySize() != 3) r.Fail("expected 3 numbers");
  return Eigen::Vector3d(r.At(size_t{0}).Number(), r.At(1).Number(), r.At(2).Number());
}

json GridToJson(const occupancy::GridSpec& g) {
  return json{{"origin", Vec3(g.origin)},
              {"dims", json::array({g.dims.x(), g.dims.y(), g.dims.z()})},
              {"voxel_size", g.voxel_size}};
}
occupancy::GridSpec ReadGrid(const Reader& r) {
  occupancy::GridSpec g;
  g.origin = ReadVec3(r.At("origin"));
  const Reader dims = r.At("dims");
  if (dims.ArraySize() != 3) dims.Fail("expected 3 integers");
  for (int i = 0; i < 3; ++i) g.dims(i) = static_cast<int>(dims.At(i).Integer(1, 1 << 16));
  g.voxel_size = r.At("voxel_size").Number();
  try {
    g.Validate();
  } catch (const std::invalid_argument& e) {
    r.Fail(e.what());
  }
  return g;
}

// Every field of HumanModelParams, so a model trained with other body sizes reloads as trained.
#define FORESIGHT_HUMAN_VEC_FIELDS(X) X(p_PL) X(p_PN) X(p_PS) X(p_PE) X(p_PW)
// clang-format 14 reflows this X-macro list differently on every pass.
// clang-format off
#define FORESIGHT_HUMAN_NUM_FIELDS(X)                                                        \
  X(hand_length) X(pelvis_radius) X(torso_radius) X(chest_radius) X(neck_radius)            \
  X(head_radius) X(upper_arm_radius) X(forearm_radius) X(hand_radius) X(left_shoulder_down) \
  X(left_elbow_flexion) X(left_arm_trans) X(sampling_arm_trans_max)
// clang-format on

json HumanToJson(const motion::HumanModelParams& h) {
  json j;
#define FORESIGHT_WRITE(f) j[#f] = Vec3(h.f);
  FORESIGHT_HUMAN_VEC_FIELDS(FORESIGHT_WRITE)
#undef FORESIGHT_WRITE
#define FORESIGHT_WRITE(f) j[#f] = h.f;
  FORESIGHT_HUMAN_NUM_FIELDS(FORESIGHT_WRITE)
#undef FORESIGHT_WRITE
  j["stretch_upper_arm"] = h.stretch_upper_arm;
  return j;
}
motion::HumanModelParams ReadHuman(const Reader& r) {
  motion::HumanModelParams h;
#define FORESIGHT_READ(f) h.f = ReadVec3(r.At(#f));
  FORESIGHT_HUMAN_VEC_FIELDS(FORESIGHT_READ)
#undef FORESIGHT_READ
#define FORESIGHT_READ(f) h.f = r.At(#f).Number();
  FORESIGHT_HUMAN_NUM_FIELDS(FORESIGHT_READ)
#undef FORESIGHT_READ
  h.stretch_upper_arm = r.At("stretch_upper_arm").Bool();
  return h;
}
#undef FORESIGHT_HUMAN_VEC_FIELDS
#undef FORESIGHT_HUMAN_NUM_FIELDS

json GmmToJson(const prediction::Gmm& g) {
  json covs = json::array();
  for (const Eigen::MatrixXd& c : g.covariances()) covs.push_back(MatrixToJson(c));
  return json{{"weights", MatrixToJson(g.weights())},
              {"means", MatrixToJson(g.means())},
              {"covariances", covs}};
}
std::shared_ptr<const prediction::Gmm> ReadGmm(const Reader& r) {
  const Eigen::MatrixXd weights = r.At("weights").Matrix(-1, 1);
  const int64_t k = weights.rows();
  const Eigen::MatrixXd means = r.At("means").Matrix(-1, k);
  const int64_t d = means.rows();
  const Reader covs = r.At("covariances");
  if (covs.ArraySize() != static_cast<size_t>(k)) {
    covs.Fail("has " + std::to_string(covs.ArraySize()) + " covariances for " + std::to_string(k) +
              " components");
  }
  std::vector<Eigen::MatrixXd> cov;
  for (int64_t i = 0; i < k; ++i) cov.push_back(covs.At(static_cast<size_t>(i)).Matrix(d, d));
  try {
    return std::make_shared<const prediction::Gmm>(Eigen::VectorXd(weights.col(0)), means,
                                                   std::move(cov));
  } catch (const std::invalid_argument& e) {
    r.Fail(e.what());
  }
}

json StatsToJson(const ClassTrainingStats& s) {
  return json{{"trajectories_used", s.trajectories_used},
              {"trajectories_skipped", s.trajectories_skipped},
              {"samples", s.samples},
              {"unique_samples", s.unique_samples},
              {"em_iterations", s.em_iterations},
              {"converged", s.converged},
              {"mean_log_likelihood", s.mean_log_likelihood},
              {"fit_seconds", s.fit_seconds}};
}
ClassTrainingStats ReadStats(const Reader& r) {
  ClassTrainingStats s;
  s.trajectories_used = static_cast<int>(r.At("trajectories_used").Integer(0, 1 << 30));
  s.trajectories_skipped = static_cast<int>(r.At("trajectories_skipped").Integer(0, 1 << 30));
  s.samples = static_cast<int>(r.At("samples").Integer(0, 1 << 30));
  s.unique_samples = static_cast<int>(r.At("unique_samples").Integer(0, 1 << 30));
  s.em_iterations = static_cast<int>(r.At("em_iterations").Integer(0, 1 << 30));
  s.converged = r.At("converged").Bool();
  s.mean_log_likelihood = r.At("mean_log_likelihood").Number();
  s.fit_seconds = r.At("fit_seconds").Number();
  return s;
}

// The names the bundle stores an enum's values under, in enum order.
constexpr const char* kScorerNames[] = {"chain", "speed", "both"};
constexpr const char* kKeyNames[] = {"distinct_postures", "progress"};
constexpr const char* kLossNames[] = {"brier", "log"};

template <typename Enum, size_t N>
Enum ReadEnum(const Reader& r, const char* const (&names)[N]) {
  const std::string value = r.String();
  for (size_t i = 0; i < N; ++i) {
    if (value == names[i]) return static_cast<Enum>(i);
  }
  std::string all;
  for (size_t i = 0; i < N; ++i) all += std::string(i == 0 ? "" : ", ") + "\"" + names[i] + "\"";
  r.Fail("must be one of " + all + ", got \"" + value + "\"");
}

json ClassifierToJson(const ClassifierConfig& c) {
  return json{{"relative_dofs", c.relative_dofs},
              {"time_scale", c.time_scale},
              {"covariance_floor", c.covariance_floor},
              {"scorer", kScorerNames[static_cast<int>(c.scorer)]},
              {"chain_states", c.chain.states},
              {"chain_covariance_floor", c.chain.covariance_floor},
              {"chain_nominal_postures", c.chain.nominal_postures},
              {"speed_hypotheses", c.speed.hypotheses},
              {"speed_min", c.speed.min_speed},
              {"speed_max", c.speed.max_speed},
              {"speed_index_rate", c.speed.index_rate},
              {"speed_covariance_floor", c.speed.covariance_floor},
              {"speed_prior_log_sd", c.speed.prior_log_sd},
              {"speed_prune_nats", c.speed.prune_nats},
              {"progress_step", c.progress_step},
              {"outlier_weight", c.outlier_weight},
              {"outlier_per_class", c.outlier_per_class},
              {"outlier_per_hypothesis", c.outlier_per_hypothesis},
              {"hand_weight", c.hand_weight},
              {"hand_components", c.hand_components},
              {"frame_period", c.frame_period},
              {"calibrate", c.calibrate},
              {"calibration_knots", c.calibration_knots},
              {"calibration_key", kKeyNames[static_cast<int>(c.calibration_key)]},
              {"calibration_loss", kLossNames[static_cast<int>(c.calibration_loss)]}};
}

ClassifierConfig ReadClassifier(const Reader& r) {
  ClassifierConfig c;
  c.relative_dofs.clear();
  const Reader dofs = r.At("relative_dofs");
  for (size_t i = 0; i < dofs.ArraySize(); ++i) {
    c.relative_dofs.push_back(static_cast<int>(dofs.At(i).Integer(0, motion::kHumanDof - 1)));
  }
  c.time_scale = r.At("time_scale").Number();
  c.covariance_floor = r.At("covariance_floor").Number();
  c.scorer = ReadEnum<prediction::ScorerKind>(r.At("scorer"), kScorerNames);
  c.chain.states = static_cast<int>(r.At("chain_states").Integer(2, 100000));
  c.chain.covariance_floor = r.At("chain_covariance_floor").Number();
  c.chain.nominal_postures = r.At("chain_nominal_postures").Number();
  c.speed.hypotheses = static_cast<int>(r.At("speed_hypotheses").Integer(1, 10000));
  c.speed.min_speed = r.At("speed_min").Number();
  c.speed.max_speed = r.At("speed_max").Number();
  c.speed.index_rate = r.At("speed_index_rate").Number();
  c.speed.covariance_floor = r.At("speed_covariance_floor").Number();
  c.speed.prior_log_sd = r.At("speed_prior_log_sd").Number();
  c.speed.prune_nats = r.At("speed_prune_nats").Number();
  c.progress_step = r.At("progress_step").Number();
  c.outlier_weight = r.At("outlier_weight").Number();
  c.outlier_per_class = r.At("outlier_per_class").Bool();
  c.outlier_per_hypothesis = r.At("outlier_per_hypothesis").Bool();
  c.hand_weight = r.At("hand_weight").Number();
  c.hand_components = static_cast<int>(r.At("hand_components").Integer(1, 100000));
  c.frame_period = r.At("frame_period").Number();
  c.calibrate = r.At("calibrate").Bool();
  c.calibration_knots = static_cast<int>(r.At("calibration_knots").Integer(1, 1000));
  c.calibration_key = ReadEnum<prediction::CalibrationKey>(r.At("calibration_key"), kKeyNames);
  c.calibration_loss = ReadEnum<prediction::CalibrationLoss>(r.At("calibration_loss"), kLossNames);
  try {
    ValidateClassifierConfig(c);
  } catch (const std::invalid_argument& e) {
    r.Fail(e.what());
  }
  return c;
}

json CalibrationToJson(const prediction::Calibration& c) {
  return json{{"calibrated", c.calibrated},   {"key", kKeyNames[static_cast<int>(c.key)]},
              {"log_scale", c.log_scale},     {"count_exponent", c.count_exponent},
              {"uniform_mix", c.uniform_mix}, {"knot_postures", c.knot_postures},
              {"knot_scales", c.knot_scales}, {"knot_mixes", c.knot_mixes},
              {"fitted_nll", c.fitted_nll},   {"fitted_samples", c.fitted_samples}};
}

std::vector<double> ReadNumbers(const Reader& r) {
  std::vector<double> out;
  for (size_t i = 0; i < r.ArraySize(); ++i) out.push_back(r.At(i).Number());
  return out;
}

prediction::Calibration ReadCalibration(const Reader& r) {
  prediction::Calibration c;
  c.calibrated = r.At("calibrated").Bool();
  c.key = ReadEnum<prediction::CalibrationKey>(r.At("key"), kKeyNames);
  c.log_scale = r.At("log_scale").Number();
  c.count_exponent = r.At("count_exponent").Number();
  c.uniform_mix = r.At("uniform_mix").Number();
  c.knot_postures = ReadNumbers(r.At("knot_postures"));
  c.knot_scales = ReadNumbers(r.At("knot_scales"));
  c.knot_mixes = ReadNumbers(r.At("knot_mixes"));
  c.fitted_nll = r.At("fitted_nll").Number();
  c.fitted_samples = static_cast<int>(r.At("fitted_samples").Integer(0, 1 << 30));
  try {
    (void)prediction::CalibrationScale(c, 1);
    (void)prediction::CalibrationMix(c, 1);
  } catch (const std::invalid_argument& e) {
    r.Fail(e.what());
  }
  return c;
}

}  // namespace

std::string SerializeBundle(const MotionModel& model) {
  const ModelInfo& info = model.info();
  json classes = json::array();
  for (const ClassModel& c : model.classes()) {
    std::vector<uint8_t> idx;
    idx.reserve(c.swept_volume->indices().size() * 4);
    for (const int64_t v : c.swept_volume->indices()) {
      const auto u = static_cast<uint32_t>(v);
      for (int b = 0; b < 4; ++b) idx.push_back(static_cast<uint8_t>((u >> (8 * b)) & 0xff));
    }
    classes.push_back(json{{"name", c.name},
                           {"gmm", GmmToJson(*c.gmm)},
                           {"regressed_q", MatrixToJson(c.regressed_q)},
                           {"swept_voxels", json::binary(std::move(idx))},
                           {"stats", StatsToJson(c.stats)}});
    classes.back()["classifier_gmm"] = GmmToJson(*c.classifier_gmm);
    if (c.hand_gmm) classes.back()["hand_gmm"] = GmmToJson(*c.hand_gmm);
  }
  json doc{{"info",
            {{"library_path", info.library_path},
             {"synthetic", info.synthetic},
             {"seed", info.seed},
             {"components", info.components},
             {"covariance_floor", info.covariance_floor},
             {"samples_per_trajectory", info.samples_per_trajectory},
             {"time_scale", info.time_scale},
             {"surface_step", info.surface_step},
             {"created_utc", info.created_utc},
             {"training_seconds", info.training_seconds},
             {"classifier", ClassifierToJson(info.classifier)},
             {"calibration", CalibrationToJson(info.calibration)}}},
           {"human", HumanToJson(model.human_model().params())},
           {"grid", GridToJson(model.grid())},
           {"classes", classes}};
  const std::vector<uint8_t> payload = json::to_cbor(doc);

  std::string out(kMagic, sizeof(kMagic));
  PutU32(&out, kBundleFormatVersion);
  PutU64(&out, payload.size());
  out.append(4, '\0');  // CRC placeholder
  out.append(reinterpret_cast<const char*>(payload.data()), payload.size());
  const uint32_t crc = Crc32(out, kHeaderSize);
  for (int i = 0; i < 4; ++i) out[20 + i] = static_cast<char>((crc >> (8 * i)) & 0xff);
  return out;
}

std::shared_ptr<const MotionModel> ParseBundle(const std::string& bytes, const std::string& what) {
  auto fail = [&](const std::string& why) -> void {
    throw std::invalid_argument(what + ": " + why);
  };
  if (bytes.size() < sizeof(kMagic) || std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0) {
    fail("not a Foresight model bundle (bad magic)");
  }
  if (bytes.size() < kHeaderSize)
    fail("truncated header (" + std::to_string(bytes.size()) + " bytes)");
  const uint32_t version = static_cast<uint32_t>(GetLE(bytes, 8, 4));
  if (version != kBundleFormatVersion) {
    fail("bundle format version " + std::to_string(version) +
         " is not supported (this build reads " + std::to_string(kBundleFormatVersion) + ")");
  }
  const uint64_t length = GetLE(bytes, 12, 8);
  if (bytes.size() - kHeaderSize < length) {
    fail("truncated: header announces " + std::to_string(length) + " payload bytes, file holds " +
         std::to_string(bytes.size() - kHeaderSize));
  }
  if (bytes.size() - kHeaderSize > length) {
    fail("trailing garbage: " + std::to_string(bytes.size() - kHeaderSize - length) +
         " bytes after the payload");
  }
  const uint32_t stored_crc = static_cast<uint32_t>(GetLE(bytes, 20, 4));
  if (Crc32(bytes, kHeaderSize) != stored_crc) fail("checksum mismatch: the file is corrupted");

  json doc;
  try {
    doc = json::from_cbor(bytes.begin() + kHeaderSize, bytes.end());
  } catch (const json::exception& e) {
    fail(std::string("malformed payload: ") + e.what());
  }

  try {
    const Reader root(doc, "bundle");
    const Reader ri = root.At("info");
    ModelInfo info;
    info.library_path = ri.At("library_path").String();
    info.synthetic = ri.At("synthetic").Bool();
    info.seed = ri.At("seed").Unsigned();
    info.components = static_cast<int>(ri.At("components").Integer(1, 10000));
    info.covariance_floor = ri.At("covariance_floor").Number();
    info.samples_per_trajectory =
        static_cast<int>(ri.At("samples_per_trajectory").Integer(2, 1 << 20));
    info.time_scale = ri.At("time_scale").Number();
    if (!(info.time_scale > 0.0)) ri.At("time_scale").Fail("must be positive");
    info.surface_step = ri.At("surface_step").Number();
    info.created_utc = ri.At("created_utc").String();
    info.training_seconds = ri.At("training_seconds").Number();
    info.classifier = ReadClassifier(ri.At("classifier"));
    info.calibration = ReadCalibration(ri.At("calibration"));

    const motion::HumanModelParams human = ReadHuman(root.At("human"));
    const occupancy::GridSpec grid = ReadGrid(root.At("grid"));

    const Reader rc = root.At("classes");
    std::vector<ClassModel> classes;
    for (size_t i = 0; i < rc.ArraySize(); ++i) {
      const Reader c = rc.At(i);
      ClassModel cm;
      cm.name = c.At("name").String();
      cm.gmm = ReadGmm(c.At("gmm"));
      cm.regressed_q = c.At("regressed_q").Matrix(motion::kHumanDof, -1);
      const Reader voxels = c.At("swept_voxels");
      try {
        cm.swept_volume = std::make_shared<const occupancy::SweptVolume>(grid, voxels.Indices());
      } catch (const std::invalid_argument& e) {
        voxels.Fail(e.what());
      }
      cm.stats = ReadStats(c.At("stats"));
      cm.classifier_gmm = ReadGmm(c.At("classifier_gmm"));
      if (c.Has("hand_gmm")) cm.hand_gmm = ReadGmm(c.At("hand_gmm"));
      classes.push_back(std::move(cm));
    }
    return std::make_shared<const MotionModel>(std::move(info), human, grid, std::move(classes));
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(what + ": " + e.what());
  }
}

namespace {

// Writes `bytes` to a new temporary file beside `target` (created exclusively, flushed and
// fsync'ed) and returns its path. Throws std::runtime_error.
std::filesystem::path WriteTemporary(const std::string& bytes,
                                     const std::filesystem::path& target) {
  namespace fs = std::filesystem;
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  // The pid alone is not unique on a shared volume: replicas in containers are often all pid 1.
  std::string name =
      (dir / ("." + target.filename().string() + ".tmp." + std::to_string(getpid()) + ".XXXXXX"))
          .string();
  const int fd = mkostemp(name.data(), O_CLOEXEC);
  if (fd < 0) {
    throw std::runtime_error(name + ": cannot create: " + std::strerror(errno));
  }
  size_t done = 0;
  bool ok = true;
  while (ok && done < bytes.size()) {
    const ssize_t n = write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    ok = n > 0;
    if (ok) done += static_cast<size_t>(n);
  }
  ok = ok && fsync(fd) == 0;
  const int err = errno;
  close(fd);
  if (!ok) {
    std::remove(name.c_str());
    throw std::runtime_error(name + ": write failed: " + std::strerror(err));
  }
  return name;
}

// Makes a rename or link in `dir` durable. Best effort: some file systems refuse to fsync a
// directory, and the file itself is already on disk.
void SyncDirectory(const std::filesystem::path& dir) {
  const int fd = open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  (void)fsync(fd);
  close(fd);
}

}  // namespace

void WriteBundleFile(const MotionModel& model, const std::string& path) {
  namespace fs = std::filesystem;
  const fs::path target(path);
  const fs::path tmp = WriteTemporary(SerializeBundle(model), target);
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw std::runtime_error(path + ": cannot rename into place: " + ec.message());
  }
  SyncDirectory(target.parent_path());
}

NewFileOutcome WriteNewBundleFile(const MotionModel& model, const std::string& path) {
  return WriteNewBundleBytes(SerializeBundle(model), path);
}

NewFileOutcome WriteNewBundleBytes(const std::string& bytes, const std::string& path) {
  namespace fs = std::filesystem;
  const fs::path target(path);
  const fs::path tmp = WriteTemporary(bytes, target);
  int rc = renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, target.c_str(), RENAME_NOREPLACE);
  int err = rc == 0 ? 0 : errno;
  if (rc != 0 && (err == EINVAL || err == ENOSYS || err == ENOTSUP)) {
    // No RENAME_NOREPLACE here (older NFS, some FUSE file systems): a hard link is just as
    // exclusive, then the temporary name goes.
    rc = link(tmp.c_str(), target.c_str());
    err = rc == 0 ? 0 : errno;
    std::remove(tmp.c_str());
  } else if (rc != 0) {
    std::remove(tmp.c_str());
  }
  if (rc != 0 && err == EEXIST) return NewFileOutcome::kExists;
  if (rc != 0) {
    throw std::runtime_error(path + ": cannot move into place: " + std::strerror(err));
  }
  SyncDirectory(target.parent_path());
  return NewFileOutcome::kWritten;
}

std::shared_ptr<const MotionModel> ReadBundleFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw std::invalid_argument(path + ": read error");
  return ParseBundle(ss.str(), path);
}

}  // namespace foresight::model
