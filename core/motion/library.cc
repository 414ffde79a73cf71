#include "core/motion/library.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <utility>

#include "core/motion/human_model.h"

namespace foresight::motion {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void Fail(const std::string& file, int line, int column, const std::string& what) {
  std::ostringstream msg;
  msg << file << ":" << line;
  if (column > 0) msg << ":" << column;
  msg << ": " << what;
  throw std::invalid_argument(msg.str());
}

std::string ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Splits `text` into lines (without the terminator, tolerating \r\n). A final empty line after
// the last newline is dropped; blank lines elsewhere are kept so line numbers stay true.
std::vector<std::string_view> SplitLines(const std::string& text) {
  std::vector<std::string_view> lines;
  size_t start = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    size_t stop = end;
    if (stop > start && text[stop - 1] == '\r') --stop;
    lines.emplace_back(text.data() + start, stop - start);
    start = end + 1;
  }
  return lines;
}

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

std::vector<std::string_view> SplitFields(std::string_view line) {
  std::vector<std::string_view> fields;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    if (comma == std::string_view::npos) {
      fields.push_back(Trim(line.substr(start)));
      break;
    }
    fields.push_back(Trim(line.substr(start, comma - start)));
    start = comma + 1;
  }
  return fields;
}

// Parses one numeric CSV field; fails with file:line:column on anything but a finite number.
double ParseNumber(std::string_view field, const std::string& file, int line, int column) {
  double value = 0.0;
  const char* first = field.data();
  const char* last = field.data() + field.size();
  if (first != last && *first == '+') ++first;
  const auto [ptr, ec] = std::from_chars(first, last, value);
  if (field.empty() || ptr != last || (ec != std::errc() && ec != std::errc::result_out_of_range)) {
    Fail(file, line, column, "not a number: '" + std::string(field) + "'");
  }
  if (ec == std::errc::result_out_of_range && std::abs(value) > 1.0) {
    Fail(file, line, column, "number out of range: '" + std::string(field) + "'");
  }
  if (!std::isfinite(value)) {
    Fail(file, line, column, "non-finite value: '" + std::string(field) + "'");
  }
  return value;
}

std::string BaseName(const std::string& path) { return fs::path(path).filename().string(); }

}  // namespace

std::string ImplausibleReason(const Eigen::Ref<const Eigen::MatrixXd>& q) {
  static const double kLimit[kHumanDof] = {10.0,     10.0,     2.5,      8 * M_PI,
                                           8 * M_PI, 8 * M_PI, 8 * M_PI, 8 * M_PI,
                                           8 * M_PI, 8 * M_PI, 0.5,      8 * M_PI};
  for (int i = 0; i < q.cols(); ++i) {
    for (int d = 0; d < kHumanDof; ++d) {
      const double v = q(d, i);
      if (v != 0.0 && std::abs(v) < std::numeric_limits<double>::min()) {
        std::ostringstream msg;
        msg << "denormal value " << v << " in " << HumanDofNames()[d] << " at sample " << i;
        return msg.str();
      }
      if (std::abs(v) > kLimit[d]) {
        std::ostringstream msg;
        msg << HumanDofNames()[d] << " = " << v << " at sample " << i
            << " is outside the human model's range +-" << kLimit[d];
        return msg.str();
      }
    }
  }
  return {};
}

int MotionLibrary::total_trajectories() const {
  int n = 0;
  for (const MotionClass& c : classes) n += static_cast<int>(c.trajectories.size());
  return n;
}

std::vector<Trajectory> LoadCompoundFile(const std::string& path, const LibraryLoadOptions& options,
                                         std::vector<SkippedTrajectory>* skipped) {
  if (options.rows_per_trajectory < 2) {
    throw std::invalid_argument("rows_per_trajectory must be >= 2, got " +
                                std::to_string(options.rows_per_trajectory));
  }
  const std::string text = ReadWholeFile(path);
  const std::vector<std::string_view> lines = SplitLines(text);
  const int rows = options.rows_per_trajectory;
  const std::string name = BaseName(path);

  std::vector<Trajectory> out;
  Trajectory current;
  int row_in_traj = 0;
  int first_line = 0;
  int traj_index = 0;
  auto finish = [&]() {
    const std::string reason = ImplausibleReason(current.q);
    if (!reason.empty()) {
      if (options.refuse_corrupt) {
        Fail(path, first_line, 0,
             "trajectory " + std::to_string(traj_index) + " is corrupt: " + reason);
      }
      if (skipped) skipped->push_back({path, traj_index, first_line, reason});
    } else {
      if (options.unwrap_angles) UnwrapAngles(&current.q);
      out.push_back(std::move(current));
    }
    ++traj_index;
  };

  for (size_t li = 0; li < lines.size(); ++li) {
    const int line_no = static_cast<int>(li) + 1;
    if (Trim(lines[li]).empty()) {
      if (li + 1 == lines.size()) break;
      Fail(path, line_no, 0, "empty line");
    }
    const std::vector<std::string_view> fields = SplitFields(lines[li]);
    if (fields.size() != static_cast<size_t>(kHumanDof) + 1) {
      Fail(path, line_no, 0,
           "expected " + std::to_string(kHumanDof + 1) + " columns (index + 12 DoF), found " +
               std::to_string(fields.size()));
    }
    const double index = ParseNumber(fields[0], path, line_no, 1);
    if (index != row_in_traj) {
      std::ostringstream msg;
      msg << "sample index " << fields[0] << " where " << row_in_traj << " was expected (each "
          << rows << "-row trajectory counts 0.." << rows - 1 << ")";
      Fail(path, line_no, 1, msg.str());
    }
    if (row_in_traj == 0) {
      current = Trajectory();
      current.q.resize(kHumanDof, rows);
      current.time.resize(rows);
      current.timed = false;
      current.source = name + " trajectory " + std::to_string(traj_index);
      first_line = line_no;
    }
    current.time(row_in_traj) = index;
    for (int d = 0; d < kHumanDof; ++d) {
      current.q(d, row_in_traj) = ParseNumber(fields[d + 1], path, line_no, d + 2);
    }
    if (++row_in_traj == rows) {
      finish();
      row_in_traj = 0;
    }
  }
  if (row_in_traj != 0) {
    Fail(path, static_cast<int>(lines.size()), 0,
         "truncated trajectory " + std::to_string(traj_index) + ": " + std::to_string(row_in_traj) +
             " of " + std::to_string(rows) + " rows (starting at line " +
             std::to_string(first_line) + ")");
  }
  if (traj_index == 0) Fail(path, 1, 0, "no trajectories in file");
  return out;
}

Trajectory LoadRawFile(const std::string& path, const LibraryLoadOptions& options) {
  const std::string text = ReadWholeFile(path);
  const std::vector<std::string_view> lines = SplitLines(text);
  if (lines.empty()) Fail(path, 1, 0, "empty file");
  const std::vector<std::string_view> header = SplitFields(lines[0]);
  int t_col = -1;
  int dof_col[kHumanDof];
  std::fill(std::begin(dof_col), std::end(dof_col), -1);
  for (size_t c = 0; c < header.size(); ++c) {
    if (header[c] == "t") t_col = static_cast<int>(c);
    for (int d = 0; d < kHumanDof; ++d) {
      if (header[c] == HumanDofNames()[d]) dof_col[d] = static_cast<int>(c);
    }
  }
  if (t_col < 0) Fail(path, 1, 0, "header has no 't' column");
  for (int d = 0; d < kHumanDof; ++d) {
    if (dof_col[d] < 0) {
      Fail(path, 1, 0, "header has no '" + std::string(HumanDofNames()[d]) + "' column");
    }
  }

  std::vector<double> times;
  std::vector<double> values;
  for (size_t li = 1; li < lines.size(); ++li) {
    const int line_no = static_cast<int>(li) + 1;
    if (Trim(lines[li]).empty()) {
      if (li + 1 == lines.size()) break;
      Fail(path, line_no, 0, "empty line");
    }
    const std::vector<std::string_view> fields = SplitFields(lines[li]);
    if (fields.size() != header.size()) {
      Fail(path, line_no, 0,
           "expected " + std::to_string(header.size()) + " columns as in the header, found " +
               std::to_string(fields.size()));
    }
    const double t = ParseNumber(fields[t_col], path, line_no, t_col + 1);
    if (std::abs(t) > kMaxLibraryTime) {
      std::ostringstream msg;
      msg << "time " << fields[t_col] << " s is beyond +-" << kMaxLibraryTime << " s";
      Fail(path, line_no, t_col + 1, msg.str());
    }
    if (!times.empty() && t < times.back()) {
      std::ostringstream msg;
      msg << "time goes backwards: t = " << fields[t_col] << " after " << times.back();
      Fail(path, line_no, t_col + 1, msg.str());
    }
    times.push_back(t);
    for (int d = 0; d < kHumanDof; ++d) {
      values.push_back(ParseNumber(fields[dof_col[d]], path, line_no, dof_col[d] + 1));
    }
  }
  if (times.size() < 2) Fail(path, static_cast<int>(lines.size()), 0, "fewer than 2 frames");

  Trajectory traj;
  traj.timed = true;
  traj.source = BaseName(path);
  traj.time =
      Eigen::Map<const Eigen::VectorXd>(times.data(), static_cast<Eigen::Index>(times.size()));
  traj.q = Eigen::Map<const Eigen::MatrixXd>(values.data(), kHumanDof,
                                             static_cast<Eigen::Index>(times.size()));
  const std::string reason = ImplausibleReason(traj.q);
  if (!reason.empty()) Fail(path, 2, 0, "implausible recording: " + reason);
  if (options.unwrap_angles) UnwrapAngles(&traj.q);
  return traj;
}

std::array<std::string, 4> KeypointColumnNames(const std::string& joint) {
  return {joint + "_x", joint + "_y", joint + "_z", joint + "_confidence"};
}

namespace {

constexpr std::string_view kKeypointSuffixes[4] = {"_x", "_y", "_z", "_confidence"};

// The joint and coordinate (0..3 = x, y, z, confidence) a keypoint column names, or -1.
int KeypointColumn(std::string_view field, std::string* joint) {
  for (int c = 0; c < 4; ++c) {
    const std::string_view suffix = kKeypointSuffixes[c];
    if (field.size() > suffix.size() &&
        field.compare(field.size() - suffix.size(), suffix.size(), suffix) == 0) {
      if (joint) *joint = std::string(field.substr(0, field.size() - suffix.size()));
      return c;
    }
  }
  return -1;
}

bool HasEveryDof(const std::vector<std::string_view>& header) {
  for (const std::string_view name : HumanDofNames()) {
    if (std::find(header.begin(), header.end(), name) == header.end()) return false;
  }
  return true;
}

}  // namespace

bool IsKeypointHeader(std::string_view header_line) {
  const std::vector<std::string_view> header = SplitFields(header_line);
  if (HasEveryDof(header)) return false;
  return std::any_of(header.begin(), header.end(),
                     [](std::string_view f) { return KeypointColumn(f, nullptr) == 3; });
}

KeypointRecording LoadKeypointFile(const std::string& path, const JointSet* joints) {
  const std::string text = ReadWholeFile(path);
  const std::vector<std::string_view> lines = SplitLines(text);
  if (lines.empty()) Fail(path, 1, 0, "empty file");
  const std::vector<std::string_view> header = SplitFields(lines[0]);
  int t_col = -1;
  // Joint name -> its four columns (-1 while missing), in header order of first appearance.
  std::vector<std::pair<std::string, std::array<int, 4>>> groups;
  for (size_t c = 0; c < header.size(); ++c) {
    if (header[c] == "t") t_col = static_cast<int>(c);
    std::string joint;
    const int coordinate = KeypointColumn(header[c], &joint);
    if (coordinate < 0) continue;
    auto it =
        std::find_if(groups.begin(), groups.end(), [&](const auto& g) { return g.first == joint; });
    if (it == groups.end()) {
      groups.push_back({joint, {-1, -1, -1, -1}});
      it = groups.end() - 1;
    }
    if (it->second[coordinate] >= 0) {
      Fail(path, 1, static_cast<int>(c) + 1, "column '" + std::string(header[c]) + "' repeated");
    }
    it->second[coordinate] = static_cast<int>(c);
  }
  if (t_col < 0) Fail(path, 1, 0, "header has no 't' column");
  if (groups.empty()) Fail(path, 1, 0, "header has no keypoint columns (<joint>_x, ...)");
  KeypointRecording rec;
  rec.source = BaseName(path);
  if (joints != nullptr) {
    rec.joints = *joints;
  } else {
    const JointSet* match = nullptr;
    for (const std::string& name : BuiltinJointSetNames()) {
      const JointSet* set = BuiltinJointSet(name);
      const bool same = set->joints.size() == groups.size() &&
                        std::all_of(groups.begin(), groups.end(),
                                    [&](const auto& g) { return set->Find(g.first) >= 0; });
      if (same) match = set;
    }
    if (match == nullptr) {
      std::string known;
      for (const std::string& n : BuiltinJointSetNames()) known += (known.empty() ? "" : ", ") + n;
      Fail(path, 1, 0,
           "its " + std::to_string(groups.size()) + " keypoint joints (first '" +
               groups.front().first + "') are no built-in joint set's (" + known +
               "): name a joint-map file for it");
    }
    rec.joints = *match;
  }
  // Columns of every joint of the set, in the set's order.
  std::vector<std::array<int, 4>> columns;
  for (const JointSet::Joint& j : rec.joints.joints) {
    const auto it = std::find_if(groups.begin(), groups.end(),
                                 [&](const auto& g) { return g.first == j.name; });
    for (int c = 0; c < 4; ++c) {
      if (it == groups.end() || it->second[c] < 0) {
        Fail(path, 1, 0,
             "header has no '" + KeypointColumnNames(j.name)[c] + "' column (joint set " +
                 rec.joints.name + ")");
      }
    }
    columns.push_back(it->second);
  }
  for (const auto& g : groups) {
    if (rec.joints.Find(g.first) < 0) {
      const int col = *std::max_element(g.second.begin(), g.second.end());
      Fail(path, 1, col + 1, "joint '" + g.first + "' is not in joint set " + rec.joints.name);
    }
  }
  std::vector<double> times;
  const Eigen::Index n = static_cast<Eigen::Index>(rec.joints.joints.size());
  for (size_t li = 1; li < lines.size(); ++li) {
    const int line_no = static_cast<int>(li) + 1;
    if (Trim(lines[li]).empty()) {
      if (li + 1 == lines.size()) break;
      Fail(path, line_no, 0, "empty line");
    }
    const std::vector<std::string_view> fields = SplitFields(lines[li]);
    if (fields.size() != header.size()) {
      Fail(path, line_no, 0,
           "expected " + std::to_string(header.size()) + " columns as in the header, found " +
               std::to_string(fields.size()));
    }
    const double t = ParseNumber(fields[t_col], path, line_no, t_col + 1);
    if (std::abs(t) > kMaxLibraryTime) {
      std::ostringstream msg;
      msg << "time " << fields[t_col] << " s is beyond +-" << kMaxLibraryTime << " s";
      Fail(path, line_no, t_col + 1, msg.str());
    }
    if (!times.empty() && t < times.back()) {
      std::ostringstream msg;
      msg << "time goes backwards: t = " << fields[t_col] << " after " << times.back();
      Fail(path, line_no, t_col + 1, msg.str());
    }
    times.push_back(t);
    KeypointFrame frame{Eigen::Matrix3Xd(3, n), Eigen::VectorXd(n)};
    for (Eigen::Index j = 0; j < n; ++j) {
      const std::array<int, 4>& col = columns[static_cast<size_t>(j)];
      for (int c = 0; c < 3; ++c) {
        const double v = ParseNumber(fields[col[c]], path, line_no, col[c] + 1);
        if (std::abs(v) > kMaxKeypointCoordinate) {
          std::ostringstream msg;
          msg << "coordinate " << v << " beyond +-" << kMaxKeypointCoordinate << " m";
          Fail(path, line_no, col[c] + 1, msg.str());
        }
        frame.p(c, j) = v;
      }
      const double confidence = ParseNumber(fields[col[3]], path, line_no, col[3] + 1);
      if (!(confidence >= 0.0 && confidence <= 1.0)) {
        Fail(path, line_no, col[3] + 1,
             "confidence outside [0, 1]: '" + std::string(fields[col[3]]) + "'");
      }
      frame.confidence(j) = confidence;
    }
    rec.frames.push_back(std::move(frame));
  }
  if (times.size() < 2) Fail(path, static_cast<int>(lines.size()), 0, "fewer than 2 frames");
  rec.time =
      Eigen::Map<const Eigen::VectorXd>(times.data(), static_cast<Eigen::Index>(times.size()));
  return rec;
}

std::string KeypointFileText(const KeypointRecording& recording) {
  std::string text = "t";
  for (const JointSet::Joint& j : recording.joints.joints) {
    for (const std::string& c : KeypointColumnNames(j.name)) text += "," + c;
  }
  text += "\n";
  char number[64];
  for (size_t i = 0; i < recording.frames.size(); ++i) {
    std::snprintf(number, sizeof(number), "%.6f", recording.time(static_cast<Eigen::Index>(i)));
    text += number;
    const KeypointFrame& f = recording.frames[i];
    for (Eigen::Index j = 0; j < f.p.cols(); ++j) {
      std::snprintf(number, sizeof(number), ",%.6f,%.6f,%.6f,%.3g", f.p(0, j), f.p(1, j), f.p(2, j),
                    f.confidence(j));
      text += number;
    }
    text += "\n";
  }
  return text;
}

Trajectory FitKeypointRecording(const KeypointRecording& recording, const HumanModel& model,
                                const LibraryLoadOptions& options, KeypointFileFit* report) {
  KeypointFitter fitter(model, recording.joints, options.keypoint_fit);
  std::vector<double> times;
  std::vector<double> values;
  double residual = 0.0;
  for (size_t i = 0; i < recording.frames.size(); ++i) {
    const double t = recording.time(static_cast<Eigen::Index>(i));
    const KeypointFitResult fit = fitter.Fit(t - recording.time(0), recording.frames[i]);
    if (fit.status != KeypointFitStatus::kFitted) continue;
    times.push_back(t);
    values.insert(values.end(), fit.q.data(), fit.q.data() + kHumanDof);
    residual += fit.residual_rms;
  }
  const int fitted = static_cast<int>(times.size());
  if (report != nullptr) {
    *report = {recording.source,
               recording.joints.name,
               static_cast<int>(recording.frames.size()),
               fitted,
               fitted > 0 ? residual / fitted : 0.0,
               fitter.body_scale()};
  }
  if (fitted < 2) {
    throw std::invalid_argument(recording.source + ": only " + std::to_string(fitted) + " of " +
                                std::to_string(recording.frames.size()) +
                                " keypoint frames fit the human model (residual above " +
                                std::to_string(options.keypoint_fit.max_residual_rms) +
                                " m or too few keypoints)");
  }
  Trajectory traj;
  traj.timed = true;
  traj.source = recording.source;
  traj.time = Eigen::Map<const Eigen::VectorXd>(times.data(), fitted);
  traj.q = Eigen::Map<const Eigen::MatrixXd>(values.data(), kHumanDof, fitted);
  if (options.unwrap_angles) UnwrapAngles(&traj.q);
  return traj;
}

namespace {

// k for a file named "compound_<k>.csv" (k decimal, at most 6 digits), else -1.
int CompoundClassIndex(const std::string& name) {
  const std::string prefix = "compound_";
  const std::string suffix = ".csv";
  if (name.size() <= prefix.size() + suffix.size() || name.compare(0, prefix.size(), prefix) != 0 ||
      name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0) {
    return -1;
  }
  const std::string digits =
      name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
  if (digits.size() > 6 ||
      !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; })) {
    return -1;
  }
  return std::stoi(digits);
}

MotionLibrary LoadCompoundLibrary(const fs::path& dir, const LibraryLoadOptions& options) {
  std::map<int, fs::path> files;
  for (const fs::directory_entry& e : fs::directory_iterator(dir)) {
    const int k = CompoundClassIndex(e.path().filename().string());
    if (e.is_regular_file() && k >= 0) files[k] = e.path();
  }
  MotionLibrary lib;
  int expected = 0;
  for (const auto& [k, path] : files) {
    if (k != expected) {
      throw std::invalid_argument(dir.string() + ": class files must be numbered 0.." +
                                  std::to_string(files.size() - 1) + "; compound_" +
                                  std::to_string(expected) + ".csv is missing");
    }
    ++expected;
    MotionClass c;
    c.name = "class_" + std::to_string(k);
    c.trajectories = LoadCompoundFile(path.string(), options, &lib.skipped);
    if (c.trajectories.empty()) {
      throw std::invalid_argument(path.string() + ": every trajectory was skipped as corrupt");
    }
    lib.classes.push_back(std::move(c));
  }
  return lib;
}

MotionLibrary LoadRawLibrary(const fs::path& dir, const LibraryLoadOptions& options) {
  const std::string labels_path = (dir / "labels.csv").string();
  const std::string text = ReadWholeFile(labels_path);
  const std::vector<std::string_view> lines = SplitLines(text);
  if (lines.empty()) Fail(labels_path, 1, 0, "empty file");
  const std::vector<std::string_view> header = SplitFields(lines[0]);
  int class_col = -1;
  int file_col = -1;
  int set_col = -1;
  for (size_t c = 0; c < header.size(); ++c) {
    if (header[c] == "class") class_col = static_cast<int>(c);
    if (header[c] == "file") file_col = static_cast<int>(c);
    if (header[c] == "joint_set") set_col = static_cast<int>(c);
  }
  const HumanModel human;
  std::map<std::string, JointSet> joint_maps;  // joint-map files read so far
  std::vector<KeypointFileFit> fits;
  if (class_col < 0 || file_col < 0)
    Fail(labels_path, 1, 0, "header needs 'class' and 'file' columns");

  std::map<int, MotionClass> by_class;
  for (size_t li = 1; li < lines.size(); ++li) {
    const int line_no = static_cast<int>(li) + 1;
    if (Trim(lines[li]).empty()) {
      if (li + 1 == lines.size()) break;
      Fail(labels_path, line_no, 0, "empty line");
    }
    const std::vector<std::string_view> fields = SplitFields(lines[li]);
    if (fields.size() != header.size()) {
      Fail(labels_path, line_no, 0,
           "expected " + std::to_string(header.size()) + " columns, found " +
               std::to_string(fields.size()));
    }
    const double cls = ParseNumber(fields[class_col], labels_path, line_no, class_col + 1);
    if (cls < 0 || cls != std::floor(cls) || cls > 10000) {
      Fail(labels_path, line_no, class_col + 1, "class must be a non-negative integer");
    }
    const std::string file(fields[file_col]);
    if (file.empty() || file.find('/') != std::string::npos ||
        file.find("..") != std::string::npos) {
      Fail(labels_path, line_no, file_col + 1,
           "file must be a plain file name in the same directory");
    }
    const std::string path = (dir / file).string();
    const std::string set_name = set_col >= 0 ? std::string(fields[set_col]) : std::string();
    MotionClass& c = by_class[static_cast<int>(cls)];
    const std::string first_line = [&] {
      std::ifstream in(path, std::ios::binary);
      std::string l;
      std::getline(in, l);
      return l;
    }();
    if (set_name.empty() && !IsKeypointHeader(first_line)) {
      c.trajectories.push_back(LoadRawFile(path, options));
      continue;
    }
    const JointSet* set = nullptr;
    if (!set_name.empty()) {
      set = BuiltinJointSet(set_name);
      if (set == nullptr) {
        const std::string& map_file = set_name;
        if (map_file.find('/') != std::string::npos || map_file.find("..") != std::string::npos) {
          Fail(labels_path, line_no, set_col + 1,
               "joint_set must name a built-in joint set or a joint-map file in the same "
               "directory");
        }
        auto it = joint_maps.find(map_file);
        if (it == joint_maps.end()) {
          if (!fs::exists(dir / map_file)) {
            std::string known;
            for (const std::string& n : BuiltinJointSetNames()) {
              known += (known.empty() ? "" : ", ") + n;
            }
            std::string message = "joint_set '";
            message += map_file;
            message += "' is no built-in joint set (";
            message += known;
            message += ") and no joint-map file in ";
            message += dir.string();
            Fail(labels_path, line_no, set_col + 1, message);
          }
          it = joint_maps.emplace(map_file, LoadJointMapFile((dir / map_file).string())).first;
        }
        set = &it->second;
      }
    }
    KeypointFileFit fit;
    c.trajectories.push_back(
        FitKeypointRecording(LoadKeypointFile(path, set), human, options, &fit));
    fits.push_back(std::move(fit));
  }
  MotionLibrary lib;
  lib.keypoint_fits = std::move(fits);
  int expected = 0;
  for (auto& [k, c] : by_class) {
    if (k != expected) {
      throw std::invalid_argument(labels_path + ": classes must be numbered 0.." +
                                  std::to_string(by_class.size() - 1) + "; class " +
                                  std::to_string(expected) + " has no motion");
    }
    ++expected;
    c.name = "class_" + std::to_string(k);
    lib.classes.push_back(std::move(c));
  }
  return lib;
}

}  // namespace

MotionLibrary LoadLibrary(const std::string& dir, const LibraryLoadOptions& options) {
  const fs::path p(dir);
  if (!fs::is_directory(p)) throw std::invalid_argument(dir + ": not a directory");
  MotionLibrary lib;
  if (fs::exists(p / "labels.csv")) {
    lib = LoadRawLibrary(p, options);
  } else if (fs::exists(p / "compound_0.csv")) {
    lib = LoadCompoundLibrary(p, options);
  } else {
    throw std::invalid_argument(dir +
                                ": not a motion library (expected compound_0.csv, compound_1.csv, "
                                "... or labels.csv with motion files)");
  }
  if (lib.classes.size() < 2) {
    throw std::invalid_argument(dir + ": a library needs at least 2 classes, found " +
                                std::to_string(lib.classes.size()));
  }
  lib.synthetic = fs::exists(p / "SYNTHETIC");
  lib.path = dir;
  return lib;
}

}  // namespace foresight::motion
