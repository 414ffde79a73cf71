#include "core/motion/library.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/motion/human_model.h"
#include "core/motion/joint_set.h"
#include "core/motion/keypoint_fit.h"
#include "tests/testing/temp_dir.h"

namespace foresight::motion {
namespace {

using foresight::testing::DataDir;
using foresight::testing::TempDir;
using ::testing::HasSubstr;

// A compound file of `trajectories` trajectories of `rows` rows; value(t, i, d) gives DoF d.
template <typename Fn>
std::string Compound(int trajectories, int rows, Fn value) {
  std::ostringstream s;
  s.precision(17);
  for (int t = 0; t < trajectories; ++t) {
    for (int i = 0; i < rows; ++i) {
      s << i;
      for (int d = 0; d < kHumanDof; ++d) s << "," << value(t, i, d);
      s << "\n";
    }
  }
  return s.str();
}

double Plain(int t, int i, int d) { return 0.01 * t + 0.001 * i + 0.01 * d; }

std::string ErrorOf(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(no error)";
}

LibraryLoadOptions Rows(int rows) {
  LibraryLoadOptions o;
  o.rows_per_trajectory = rows;
  return o;
}

TEST(CompoundFile, ReadsTrajectoriesValuesAndIndexTime) {
  TempDir dir;
  const std::string path = dir.Write("compound_0.csv", Compound(3, 5, Plain));
  std::vector<SkippedTrajectory> skipped;
  const std::vector<Trajectory> trajs = LoadCompoundFile(path, Rows(5), &skipped);
  ASSERT_EQ(trajs.size(), 3u);
  EXPECT_TRUE(skipped.empty());
  for (int t = 0; t < 3; ++t) {
    EXPECT_FALSE(trajs[t].timed);
    ASSERT_EQ(trajs[t].q.rows(), kHumanDof);
    ASSERT_EQ(trajs[t].q.cols(), 5);
    for (int i = 0; i < 5; ++i) {
      EXPECT_EQ(trajs[t].time(i), i);
      for (int d = 0; d < kHumanDof; ++d) EXPECT_DOUBLE_EQ(trajs[t].q(d, i), Plain(t, i, d));
    }
  }
  EXPECT_THAT(trajs[2].source, HasSubstr("compound_0.csv trajectory 2"));
}

TEST(CompoundFile, WrongColumnCountNamesFileAndLine) {
  TempDir dir;
  std::string text = Compound(1, 5, Plain);
  text += "0,1,2\n";
  const std::string path = dir.Write("c.csv", text);
  EXPECT_THAT(ErrorOf([&] { (void)LoadCompoundFile(path, Rows(5), nullptr); }),
              HasSubstr("c.csv:6: expected 13 columns (index + 12 DoF), found 3"));
}

TEST(CompoundFile, NonNumericNamesLineAndColumn) {
  TempDir dir;
  std::string text = Compound(1, 5, Plain);
  const size_t line3 = text.find('\n', text.find('\n') + 1) + 1;
  const size_t comma = text.find(',', text.find(',', line3) + 1);  // third field on line 3
  text.replace(comma + 1, 1, "x");
  const std::string path = dir.Write("c.csv", text);
  EXPECT_THAT(ErrorOf([&] { (void)LoadCompoundFile(path, Rows(5), nullptr); }),
              HasSubstr("c.csv:3:3: not a number"));
}

TEST(CompoundFile, NonFiniteIsRefused) {
  TempDir dir;
  const std::string path = dir.Write(
      "c.csv", Compound(1, 4, [](int, int i, int d) { return i == 2 && d == 4 ? NAN : 0.5; }));
  EXPECT_THAT(ErrorOf([&] { (void)LoadCompoundFile(path, Rows(4), nullptr); }),
              HasSubstr("c.csv:3:6: non-finite value"));
  const std::string inf = dir.Write("i.csv", "0,inf,0,0,0,0,0,0,0,0,0,0,0\n");
  EXPECT_THAT(ErrorOf([&] { (void)LoadCompoundFile(inf, Rows(1 + 1), nullptr); }),
              HasSubstr("i.csv:1:2: non-finite value"));
}

TEST(CompoundFile, IndexNotRestartingIsRefused) {
  TempDir dir;
  std::string text = Compound(2, 4, Plain);
  // Line 5 starts the second trajectory; make it continue counting instead of restarting.
  size_t pos = 0;
  for (int i = 0; i < 4; ++i) pos = text.find('\n', pos) + 1;
  text.replace(pos, 1, "4");
  const std::string path = dir.Write("c.csv", text);
  EXPECT_THAT(ErrorOf([&] { (void)LoadCompoundFile(path, Rows(4), nullptr); }),
              HasSubstr("c.csv:5:1: sample index 4 where 0 was expected"));
}

TEST(CompoundFile, TruncatedTrajectoryIsRefused) {
  TempDir dir;
  std::string text = Compound(2, 4, Plain);
  text.resize(text.rfind('\n', text.size() - 2) + 1);  // drop the last row
  const std::string path = dir.Write("c.csv", text);
  EXPECT_THAT(ErrorOf([&] { (void)LoadCompoundFile(path, Rows(4), nullptr); }),
              HasSubstr("truncated trajectory 1: 3 of 4 rows (starting at line 5)"));
}

TEST(CompoundFile, CorruptTrajectoryIsSkippedOrRefused) {
  TempDir dir;
  const std::string path =
      dir.Write("c.csv", Compound(3, 4, [](int t, int i, int d) {
                  return t == 1 && i == 2 && d == 9 ? 2.42092e-322 : Plain(t, i, d);
                }));
  std::vector<SkippedTrajectory> skipped;
  const std::vector<Trajectory> trajs = LoadCompoundFile(path, Rows(4), &skipped);
  EXPECT_EQ(trajs.size(), 2u);
  ASSERT_EQ(skipped.size(), 1u);
  EXPECT_EQ(skipped[0].trajectory, 1);
  EXPECT_EQ(skipped[0].first_line, 5);
  EXPECT_THAT(skipped[0].reason, HasSubstr("denormal"));
  EXPECT_THAT(skipped[0].reason, HasSubstr("rShoulderY"));

  LibraryLoadOptions strict = Rows(4);
  strict.refuse_corrupt = true;
  EXPECT_THAT(ErrorOf([&] { (void)LoadCompoundFile(path, strict, nullptr); }),
              HasSubstr("c.csv:5: trajectory 1 is corrupt"));
}

TEST(CompoundFile, ImplausiblePositionIsCorrupt) {
  TempDir dir;
  const std::string path = dir.Write(
      "c.csv", Compound(2, 4, [](int t, int, int d) { return t == 0 && d == 0 ? 37.5 : 0.1; }));
  std::vector<SkippedTrajectory> skipped;
  EXPECT_EQ(LoadCompoundFile(path, Rows(4), &skipped).size(), 1u);
  ASSERT_EQ(skipped.size(), 1u);
  EXPECT_THAT(skipped[0].reason, HasSubstr("PelvisTransX = 37.5"));
}

TEST(CompoundFile, AnglesAreUnwrappedAlongTrajectory) {
  TempDir dir;
  // rShoulderY (DoF 9) crosses +pi: 3.0, 3.1, -3.1 (= 3.1832), -3.0 (= 3.2832).
  const double raw[4] = {3.0, 3.1, -3.1, -3.0};
  const std::string path =
      dir.Write("c.csv", Compound(1, 4, [&](int, int i, int d) { return d == 9 ? raw[i] : 0.0; }));
  const std::vector<Trajectory> trajs = LoadCompoundFile(path, Rows(4), nullptr);
  ASSERT_EQ(trajs.size(), 1u);
  EXPECT_NEAR(trajs[0].q(9, 2), -3.1 + 2 * M_PI, 1e-12);
  EXPECT_NEAR(trajs[0].q(9, 3), -3.0 + 2 * M_PI, 1e-12);
  LibraryLoadOptions raw_opts = Rows(4);
  raw_opts.unwrap_angles = false;
  EXPECT_DOUBLE_EQ(LoadCompoundFile(path, raw_opts, nullptr)[0].q(9, 2), -3.1);
}

TEST(Unwrap, LeavesTranslationsAlone) {
  Eigen::MatrixXd q = Eigen::MatrixXd::Zero(kHumanDof, 2);
  q(0, 1) = 7.0;                                      // PelvisTransX jump: not an angle
  q(static_cast<int>(HumanDof::kArmTrans), 1) = 4.0;  // prismatic
  q(static_cast<int>(HumanDof::kElbowZ), 1) = 6.0;    // angle: 6 - 2pi
  UnwrapAngles(&q);
  EXPECT_EQ(q(0, 1), 7.0);
  EXPECT_EQ(q(static_cast<int>(HumanDof::kArmTrans), 1), 4.0);
  EXPECT_NEAR(q(static_cast<int>(HumanDof::kElbowZ), 1), 6.0 - 2 * M_PI, 1e-12);
}

// A trajectory whose angle DoFs wander over several turns and are wrapped into (-pi, pi], as a
// recording is; the translations are left alone.
Eigen::MatrixXd WrappedWander(int postures, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> step(0.0, 0.4);
  Eigen::MatrixXd q = Eigen::MatrixXd::Zero(kHumanDof, postures);
  for (int i = 1; i < postures; ++i) {
    for (int d = 0; d < kHumanDof; ++d) q(d, i) = q(d, i - 1) + step(rng);
  }
  for (int d = 0; d < kHumanDof; ++d) {
    if (!IsAngleDof(d)) continue;
    for (int i = 0; i < postures; ++i) q(d, i) = std::remainder(q(d, i), 2 * M_PI);
  }
  return q;
}

TEST(AngleUnwrapper, APostureStreamUnwrapsExactlyAsTheWholeTrajectory) {
  const Eigen::MatrixXd wrapped = WrappedWander(400, 3);
  Eigen::MatrixXd whole = wrapped;
  UnwrapAngles(&whole);
  ASSERT_GT((whole - wrapped).cwiseAbs().maxCoeff(), 6.0) << "the data must wrap";
  AngleUnwrapper unwrapper;
  for (int i = 0; i < wrapped.cols(); ++i) {
    const Eigen::VectorXd streamed = unwrapper.Unwrap(wrapped.col(i));
    unwrapper.Accept();
    ASSERT_EQ(streamed, Eigen::VectorXd(whole.col(i))) << "posture " << i;  // bit for bit
  }
}

TEST(AngleUnwrapper, AnUnwrappedStreamPassesUnchanged) {
  Eigen::MatrixXd q = WrappedWander(300, 4);
  UnwrapAngles(&q);
  AngleUnwrapper unwrapper;
  for (int i = 0; i < q.cols(); ++i) {
    const Eigen::VectorXd again = unwrapper.Unwrap(q.col(i));
    unwrapper.Accept();
    ASSERT_EQ(again, Eigen::VectorXd(q.col(i))) << "posture " << i;
  }
}

TEST(AngleUnwrapper, APostureThatWasNotAcceptedIsNotTheReference) {
  const int elbow = static_cast<int>(HumanDof::kElbowZ);
  Eigen::VectorXd a = Eigen::VectorXd::Zero(kHumanDof);
  a[elbow] = 3.0;
  Eigen::VectorXd refused = a;
  refused[elbow] = -3.0;  // 0.28 rad on, across +pi
  Eigen::VectorXd next = a;
  next[elbow] = 3.1;
  AngleUnwrapper unwrapper;
  (void)unwrapper.Unwrap(a);
  unwrapper.Accept();
  EXPECT_NEAR(unwrapper.Unwrap(refused)[elbow], -3.0 + 2 * M_PI, 1e-12);  // not accepted
  EXPECT_EQ(unwrapper.Unwrap(next)[elbow], 3.1) << "unwrapped against the accepted 3.0";
  unwrapper.Accept();
  unwrapper.Reset();
  EXPECT_EQ(unwrapper.Unwrap(refused)[elbow], -3.0) << "no reference after Reset";
}

std::string RawHeader() {
  std::string h = "t,dt";
  for (std::string_view n : HumanDofNames()) h += "," + std::string(n);
  return h + ",lShoulderX\n";
}

TEST(RawFile, ReadsTimedFramesByHeaderName) {
  TempDir dir;
  std::string text = RawHeader();
  for (int i = 0; i < 3; ++i) {
    text += std::to_string(0.02 * i) + ",0.02";
    for (int d = 0; d < kHumanDof; ++d) text += "," + std::to_string(0.01 * d + 0.05 * i);
    text += ",9\n";
  }
  const Trajectory t = LoadRawFile(dir.Write("m.csv", text), {});
  EXPECT_TRUE(t.timed);
  ASSERT_EQ(t.size(), 3);
  EXPECT_NEAR(t.duration(), 0.04, 1e-12);
  EXPECT_NEAR(t.q(11, 2), 0.21, 1e-9);
}

TEST(RawFile, TimeGoingBackwardsIsRefused) {
  TempDir dir;
  std::string text = RawHeader();
  const double times[3] = {0.0, 0.05, 0.04};
  for (double t : times) {
    text += std::to_string(t) + ",0";
    for (int d = 0; d < kHumanDof; ++d) text += ",0.1";
    text += ",0\n";
  }
  EXPECT_THAT(ErrorOf([&] { (void)LoadRawFile(dir.Write("m.csv", text), {}); }),
              HasSubstr("m.csv:4:1: time goes backwards"));
}

TEST(RawFile, MissingDofColumnIsRefused) {
  TempDir dir;
  const std::string text = "t,dt,PelvisTransX\n0,0,1\n0.1,0.1,1\n";
  EXPECT_THAT(ErrorOf([&] { (void)LoadRawFile(dir.Write("m.csv", text), {}); }),
              HasSubstr("m.csv:1: header has no 'PelvisTransY' column"));
}

// A keypoint recording header of `set`'s joints (all four columns each).
std::string KeypointHeader(const JointSet& set) {
  std::string h = "t";
  for (const JointSet::Joint& j : set.joints) {
    for (const std::string& c : KeypointColumnNames(j.name)) h += "," + c;
  }
  return h;
}

// Rows of the BODY_25 keypoints of the human model at rest, moving 1 cm per frame along x.
std::string Body25Rows(int frames) {
  const HumanModel model;
  std::string text;
  for (int i = 0; i < frames; ++i) {
    Eigen::VectorXd q = Eigen::VectorXd::Zero(kHumanDof);
    q << 0.01 * i, -1.8, 0.76, 1.3, 0.05, 0.0, 0.0, 1.39, -0.1, -0.27, 0.1, 0.35;
    const KeypointFrame f = RenderKeypoints(model, Body25JointSet(), q);
    text += std::to_string(0.03 * i);
    for (Eigen::Index j = 0; j < f.p.cols(); ++j) {
      for (int c = 0; c < 3; ++c) text += "," + std::to_string(f.p(c, j));
      text += "," + std::to_string(f.confidence(j));
    }
    text += "\n";
  }
  return text;
}

TEST(KeypointFile, ReadsAndRecognisesTheJointSet) {
  TempDir dir;
  EXPECT_TRUE(IsKeypointHeader(KeypointHeader(Body25JointSet())));
  EXPECT_FALSE(IsKeypointHeader(RawHeader()));
  const std::string path =
      dir.Write("k.csv", KeypointHeader(Body25JointSet()) + "\n" + Body25Rows(5));
  const KeypointRecording rec = LoadKeypointFile(path);
  EXPECT_EQ(rec.joints.name, "body_25");
  EXPECT_EQ(rec.source, "k.csv");
  ASSERT_EQ(rec.frames.size(), 5u);
  EXPECT_NEAR(rec.time(4), 0.12, 1e-9);
  EXPECT_EQ(rec.frames[0].p.cols(), 25);
  EXPECT_EQ(rec.frames[0].confidence(0), 0.0);  // the nose has no landmark: rendered unseen
  EXPECT_EQ(rec.frames[0].confidence(1), 1.0);
  // The text written reads back as the recording.
  const KeypointRecording again = LoadKeypointFile(dir.Write("k2.csv", KeypointFileText(rec)));
  ASSERT_EQ(again.frames.size(), 5u);
  EXPECT_LT((again.frames[3].p - rec.frames[3].p).cwiseAbs().maxCoeff(), 1e-6);
  // Fitted into a trajectory: the pelvis moves 1 cm per frame.
  const Trajectory t = FitKeypointRecording(rec, HumanModel(), {});
  ASSERT_EQ(t.size(), 5);
  EXPECT_TRUE(t.timed);
  EXPECT_NEAR(t.q(0, 4) - t.q(0, 0), 0.04, 1e-4);
}

// The first row of `rows` with field `index` replaced by `value`.
std::string WithField(const std::string& rows, int index, const std::string& value) {
  std::vector<std::string> fields;
  std::stringstream line(rows.substr(0, rows.find('\n')));
  std::string f;
  while (std::getline(line, f, ',')) fields.push_back(f);
  fields[static_cast<std::size_t>(index)] = value;
  std::string out;
  for (std::size_t i = 0; i < fields.size(); ++i) out += (i ? "," : "") + fields[i];
  return out + "\n";
}

TEST(KeypointFile, MalformedFilesNameLineAndColumn) {
  TempDir dir;
  const std::string header = KeypointHeader(Body25JointSet());
  const std::string rows = Body25Rows(3);
  struct Case {
    std::string text;
    std::string expected;
  };
  std::string no_heel = header.substr(0, header.rfind(",RHeel_x")) + "\n";
  std::string extra = header + ",LKnuckle_x,LKnuckle_y,LKnuckle_z,LKnuckle_confidence\n";
  std::string bad_confidence = header + "\n" + rows;
  bad_confidence.replace(bad_confidence.rfind(",1.000000"), 9, ",1.500000");
  const Case cases[] = {
      {header.substr(2) + "\n" + rows, "no 't' column"},
      {"t,a,b\n0,1,2\n", "no keypoint columns"},
      {no_heel + rows, "are no built-in joint set"},
      {extra + rows, "are no built-in joint set"},
      {header + "\n" + rows.substr(0, rows.find('\n') + 1), "fewer than 2 frames"},
      {header + "\n1,2,3\n", ":2: expected"},
      {bad_confidence, "confidence outside [0, 1]"},
      {header + "\n" + WithField(rows, 5, "abc"), "not a number: 'abc'"},
      {header + "\n" + WithField(rows, 5, "2000"), "beyond +-1000 m"},
      {header + "\n" + rows + WithField(rows, 0, "0.01"), "time goes backwards"},
      {header + "\n" + WithField(rows, 0, "1e300"), "s is beyond +-1e+07 s"},
  };
  for (const Case& c : cases) {
    EXPECT_THAT(ErrorOf([&] { (void)LoadKeypointFile(dir.Write("bad.csv", c.text)); }),
                HasSubstr(c.expected))
        << c.text.substr(0, 200);
  }
  // Against a named set, its joints are required and others refused.
  EXPECT_THAT(ErrorOf([&] {
                (void)LoadKeypointFile(dir.Write("b.csv", header + "\n" + rows),
                                       &AzureKinectJointSet());
              }),
              HasSubstr("no 'PELVIS_x' column"));
}

TEST(Library, RawKeypointMotionsAreFittedWithTheNamedJointSet) {
  TempDir dir;
  const std::string rows = Body25Rows(6);
  // A joint map of its own: BODY_25's names, only the trunk and the right arm.
  dir.Write("lab.json", R"({"name": "lab", "joints": [
      {"name": "Neck", "landmark": "neck_base"}, {"name": "RShoulder", "landmark": "right_shoulder"},
      {"name": "RElbow", "landmark": "right_elbow"}, {"name": "RWrist", "landmark": "right_wrist"},
      {"name": "LShoulder", "landmark": "left_shoulder"}, {"name": "MidHip", "landmark": "mid_hip"},
      {"name": "RHip", "landmark": "right_hip"}, {"name": "LHip", "landmark": "left_hip"}]})");
  std::string lab_header = "t";
  for (const char* j :
       {"Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "MidHip", "RHip", "LHip"}) {
    for (const std::string& c : KeypointColumnNames(j)) lab_header += "," + c;
  }
  // The lab file holds the same rows without the unmapped joints.
  const KeypointRecording full =
      LoadKeypointFile(dir.Write("full.csv", KeypointHeader(Body25JointSet()) + "\n" + rows));
  std::string lab_rows;
  for (std::size_t i = 0; i < full.frames.size(); ++i) {
    lab_rows += std::to_string(full.time(static_cast<Eigen::Index>(i)));
    for (const char* j :
         {"Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "MidHip", "RHip", "LHip"}) {
      const int k = Body25JointSet().Find(j);
      for (int c = 0; c < 3; ++c) lab_rows += "," + std::to_string(full.frames[i].p(c, k));
      lab_rows += ",1";
    }
    lab_rows += "\n";
  }
  dir.Write("a.csv", KeypointHeader(Body25JointSet()) + "\n" + rows);
  dir.Write("b.csv", lab_header + "\n" + lab_rows);
  std::string angles = RawHeader();
  for (int i = 0; i < 3; ++i) {
    angles += std::to_string(0.02 * i) + ",0.02";
    for (int d = 0; d < kHumanDof; ++d) angles += "," + std::to_string(0.01 * d + 0.05 * i);
    angles += ",9\n";
  }
  dir.Write("c.csv", angles);
  dir.Write("labels.csv",
            "class,file,joint_set\n0,a.csv,\n1,b.csv,lab.json\n1,c.csv,\n0,a.csv,body_25\n");
  const MotionLibrary lib = LoadLibrary(dir.path());
  ASSERT_EQ(lib.classes.size(), 2u);
  ASSERT_EQ(lib.classes[0].trajectories.size(), 2u);
  ASSERT_EQ(lib.classes[1].trajectories.size(), 2u);
  ASSERT_EQ(lib.keypoint_fits.size(), 3u);
  EXPECT_EQ(lib.keypoint_fits[0].joint_set, "body_25");  // recognised from its columns
  EXPECT_EQ(lib.keypoint_fits[1].joint_set, "lab");
  EXPECT_EQ(lib.keypoint_fits[1].fitted, 6);
  EXPECT_LT(
      (lib.classes[0].trajectories[0].q - lib.classes[1].trajectories[0].q).cwiseAbs().maxCoeff(),
      1e-4);
  EXPECT_EQ(lib.classes[1].trajectories[1].size(), 3);  // the angle file, as before

  dir.Write("labels.csv", "class,file,joint_set\n0,a.csv,kinect_v2\n1,b.csv,lab.json\n");
  EXPECT_THAT(ErrorOf([&] { (void)LoadLibrary(dir.path()); }),
              HasSubstr("labels.csv:2:3: joint_set 'kinect_v2' is no built-in joint set"));
  dir.Write("labels.csv", "class,file,joint_set\n0,a.csv,../lab.json\n1,b.csv,lab.json\n");
  EXPECT_THAT(ErrorOf([&] { (void)LoadLibrary(dir.path()); }), HasSubstr("joint_set must name"));
  dir.Write("bad.json", R"({"name": "bad", "joints": [{"name": "Neck", "landmark": "chin"}]})");
  dir.Write("labels.csv", "class,file,joint_set\n0,a.csv,\n1,b.csv,bad.json\n");
  EXPECT_THAT(ErrorOf([&] { (void)LoadLibrary(dir.path()); }),
              HasSubstr("bad.json: joint set 'bad': joints[0].landmark"));
  // Keypoints no posture fits: the motion is refused, naming the file.
  std::string far = lab_rows;
  for (char& ch : far) {
    if (ch == '-') ch = '+';  // mirrors y: the right arm to the left of the left shoulder
  }
  dir.Write("b.csv", lab_header + "\n" + far);
  dir.Write("labels.csv", "class,file,joint_set\n0,a.csv,\n1,b.csv,lab.json\n");
  EXPECT_THAT(ErrorOf([&] { (void)LoadLibrary(dir.path()); }), HasSubstr("b.csv: only"));
}

TEST(Library, DetectsLayoutAndRejectsOtherDirectories) {
  TempDir dir;
  dir.Write("a/compound_0.csv", Compound(2, 100, Plain));
  dir.Write("a/compound_1.csv", Compound(2, 100, Plain));
  const MotionLibrary lib = LoadLibrary(dir.File("a"));
  EXPECT_EQ(lib.classes.size(), 2u);
  EXPECT_EQ(lib.total_trajectories(), 4);
  EXPECT_FALSE(lib.synthetic);
  dir.Write("b/readme.txt", "nothing");
  EXPECT_THAT(ErrorOf([&] { (void)LoadLibrary(dir.File("b")); }),
              HasSubstr("not a motion library"));
  dir.Write("c/compound_0.csv", Compound(1, 100, Plain));
  dir.Write("c/compound_2.csv", Compound(1, 100, Plain));
  EXPECT_THAT(ErrorOf([&] { (void)LoadLibrary(dir.File("c")); }),
              HasSubstr("compound_1.csv is missing"));
}

TEST(RealData, Rafi8SkipsTheCorruptTrajectoryOfClass6) {
  const std::string dir = DataDir("rafi8");
  if (dir.empty()) GTEST_SKIP() << "real recordings not present at " << FORESIGHT_DATA_DIR;
  const MotionLibrary lib = LoadLibrary(dir);
  ASSERT_EQ(lib.classes.size(), 8u);
  for (const MotionClass& c : lib.classes) EXPECT_EQ(c.trajectories.size(), 25u) << c.name;
  ASSERT_EQ(lib.skipped.size(), 1u);
  EXPECT_THAT(lib.skipped[0].file, HasSubstr("compound_6.csv"));
  EXPECT_EQ(lib.skipped[0].trajectory, 0);
  EXPECT_EQ(lib.skipped[0].first_line, 1);
  // rShoulderY is continuous after unwrapping: no step larger than pi anywhere.
  for (const MotionClass& c : lib.classes) {
    for (const Trajectory& t : c.trajectories) {
      for (int i = 1; i < t.size(); ++i) {
        ASSERT_LT(std::abs(t.q(9, i) - t.q(9, i - 1)), M_PI) << t.source << " sample " << i;
      }
    }
  }
  LibraryLoadOptions strict;
  strict.refuse_corrupt = true;
  EXPECT_THAT(ErrorOf([&] { (void)LoadLibrary(dir, strict); }),
              HasSubstr("compound_6.csv:1: trajectory 0 is corrupt"));
}

TEST(RealData, Iros8RawHasTimedMotionsPerLabel) {
  const std::string dir = DataDir("iros8-raw");
  if (dir.empty()) GTEST_SKIP() << "real recordings not present at " << FORESIGHT_DATA_DIR;
  const MotionLibrary lib = LoadLibrary(dir);
  ASSERT_EQ(lib.classes.size(), 8u);
  EXPECT_EQ(lib.total_trajectories(), 200);
  for (const MotionClass& c : lib.classes) {
    for (const Trajectory& t : c.trajectories) {
      EXPECT_TRUE(t.timed);
      EXPECT_GE(t.size(), 61);
      EXPECT_LE(t.size(), 155);
      EXPECT_GT(t.duration(), 1.0);
      EXPECT_LT(t.duration(), 3.5);
    }
  }
}

TEST(Resample, KeepsEndpointsAndInterpolatesLinearly) {
  Trajectory t;
  t.timed = true;
  t.time = Eigen::Vector3d(0.0, 1.0, 3.0);
  t.q = Eigen::MatrixXd::Zero(kHumanDof, 3);
  t.q.row(0) << 0.0, 1.0, 5.0;
  const Trajectory r = ResampleUniform(t, 4);  // times 0, 1, 2, 3
  ASSERT_EQ(r.size(), 4);
  EXPECT_DOUBLE_EQ(r.q(0, 0), 0.0);
  EXPECT_DOUBLE_EQ(r.q(0, 1), 1.0);
  EXPECT_DOUBLE_EQ(r.q(0, 2), 3.0);
  EXPECT_DOUBLE_EQ(r.q(0, 3), 5.0);
  EXPECT_THROW((void)ResampleUniform(t, 1), std::invalid_argument);
}

}  // namespace
}  // namespace foresight::motion
