#include "core/motion/library.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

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
