#include "core/motion/synth.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/motion/human_model.h"
#include "core/motion/library.h"

namespace foresight::motion {
namespace {

namespace fs = std::filesystem;

SynthParams Small(std::uint64_t seed = 1, int per_class = 6) {
  SynthParams p;
  p.seed = seed;
  p.per_class = per_class;
  return p;
}

std::string ReadText(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A fresh empty directory for one test.
fs::path TestDir(const std::string& name) {
  fs::path dir = fs::path(::testing::TempDir()) / ("foresight_synth_" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

bool SameLibrary(const MotionLibrary& a, const MotionLibrary& b) {
  if (a.classes.size() != b.classes.size()) return false;
  for (std::size_t k = 0; k < a.classes.size(); ++k) {
    const auto& ta = a.classes[k].trajectories;
    const auto& tb = b.classes[k].trajectories;
    if (ta.size() != tb.size()) return false;
    for (std::size_t j = 0; j < ta.size(); ++j) {
      if (ta[j].q.cols() != tb[j].q.cols() || ta[j].q != tb[j].q || ta[j].time != tb[j].time) {
        return false;
      }
    }
  }
  return true;
}

// Nearest-class-mean classification of postures, DoFs standardised by the pooled within-class sd
// (a diagonal LDA), trained on `train` and scored on `test`; `pick` chooses a trajectory's posture.
template <typename Pick>
double NearestMeanAccuracy(const MotionLibrary& train, const MotionLibrary& test, Pick pick) {
  const int classes = static_cast<int>(train.classes.size());
  std::vector<Eigen::VectorXd> means(classes, Eigen::VectorXd::Zero(kHumanDof));
  for (int k = 0; k < classes; ++k) {
    for (const Trajectory& t : train.classes[k].trajectories) means[k] += pick(t);
    means[k] /= static_cast<double>(train.classes[k].trajectories.size());
  }
  Eigen::VectorXd var = Eigen::VectorXd::Zero(kHumanDof);
  int n = 0;
  for (int k = 0; k < classes; ++k) {
    for (const Trajectory& t : train.classes[k].trajectories) {
      const Eigen::VectorXd d = pick(t) - means[k];
      var += d.cwiseProduct(d);
      ++n;
    }
  }
  const Eigen::VectorXd sd = (var / n).cwiseMax(1e-12).cwiseSqrt();
  int right = 0;
  int total = 0;
  for (int k = 0; k < classes; ++k) {
    for (const Trajectory& t : test.classes[k].trajectories) {
      const Eigen::VectorXd q = pick(t);
      int best = -1;
      double best_d = 1e300;
      for (int m = 0; m < classes; ++m) {
        const double d = (q - means[m]).cwiseQuotient(sd).squaredNorm();
        if (d < best_d) {
          best_d = d;
          best = m;
        }
      }
      right += best == k;
      ++total;
    }
  }
  return static_cast<double>(right) / total;
}

TEST(SynthTest, DeterministicForASeed) {
  const MotionLibrary a = SynthesizeLibrary(Small(42));
  const MotionLibrary b = SynthesizeLibrary(Small(42));
  const MotionLibrary c = SynthesizeLibrary(Small(43));
  EXPECT_TRUE(SameLibrary(a, b));
  EXPECT_FALSE(SameLibrary(a, c));
  EXPECT_EQ(a.path, b.path);
  EXPECT_NE(a.path.find("seed=42"), std::string::npos) << a.path;
}

TEST(SynthTest, ShapesAndCounts) {
  SynthParams p = Small(5, 4);
  p.classes = 5;
  const MotionLibrary lib = SynthesizeLibrary(p);
  EXPECT_TRUE(lib.synthetic);
  EXPECT_EQ(lib.path.rfind("synthetic:", 0), 0u);
  ASSERT_EQ(lib.classes.size(), 5u);
  EXPECT_EQ(lib.total_trajectories(), 20);
  int id = 0;
  for (std::size_t k = 0; k < lib.classes.size(); ++k) {
    EXPECT_EQ(lib.classes[k].name, "class_" + std::to_string(k));
    ASSERT_EQ(lib.classes[k].trajectories.size(), 4u);
    for (const Trajectory& t : lib.classes[k].trajectories) {
      char name[32];
      std::snprintf(name, sizeof(name), "motion_%03d.csv", id++);
      EXPECT_EQ(t.source, name);
      EXPECT_TRUE(t.timed);
      EXPECT_EQ(t.q.rows(), kHumanDof);
      EXPECT_EQ(t.time.size(), t.q.cols());
      EXPECT_EQ(t.time(0), 0.0);
      for (int i = 1; i < t.size(); ++i) EXPECT_GE(t.time(i), t.time(i - 1));
      // Frames at about frame_rate_hz.
      const double rate = (t.size() - 1) / t.duration();
      EXPECT_GT(rate, 0.85 * p.frame_rate_hz);
      EXPECT_LT(rate, 1.15 * p.frame_rate_hz);
    }
  }
}

TEST(SynthTest, PosturesStayWithinTheDataRanges) {
  const MotionLibrary lib = SynthesizeLibrary(Small(7, 25));
  const auto& ranges = SynthDofRanges();
  Eigen::VectorXd lo = Eigen::VectorXd::Constant(kHumanDof, 1e9);
  Eigen::VectorXd hi = Eigen::VectorXd::Constant(kHumanDof, -1e9);
  for (const MotionClass& c : lib.classes) {
    for (const Trajectory& t : c.trajectories) {
      lo = lo.cwiseMin(t.q.rowwise().minCoeff());
      hi = hi.cwiseMax(t.q.rowwise().maxCoeff());
    }
  }
  for (int d = 0; d < kHumanDof; ++d) {
    EXPECT_GE(lo(d), ranges[d].first) << HumanDofNames()[d];
    EXPECT_LE(hi(d), ranges[d].second) << HumanDofNames()[d];
  }
  EXPECT_GE(lo(static_cast<int>(HumanDof::kArmTrans)), 0.07);
  EXPECT_LE(hi(static_cast<int>(HumanDof::kArmTrans)), 0.13);

  // Against the real recordings when present: within their range widened by 10% of its width.
  const std::string dir = std::string(FORESIGHT_DATA_DIR) + "/iros8";
  if (!fs::exists(dir + "/compound_0.csv")) GTEST_SKIP() << "real data not found under " << dir;
  const MotionLibrary real = LoadLibrary(dir);
  Eigen::VectorXd rlo = Eigen::VectorXd::Constant(kHumanDof, 1e9);
  Eigen::VectorXd rhi = Eigen::VectorXd::Constant(kHumanDof, -1e9);
  for (const MotionClass& c : real.classes) {
    for (const Trajectory& t : c.trajectories) {
      rlo = rlo.cwiseMin(t.q.rowwise().minCoeff());
      rhi = rhi.cwiseMax(t.q.rowwise().maxCoeff());
    }
  }
  for (int d = 0; d < kHumanDof; ++d) {
    const double margin = 0.1 * (rhi(d) - rlo(d));
    EXPECT_GE(lo(d), rlo(d) - margin) << HumanDofNames()[d];
    EXPECT_LE(hi(d), rhi(d) + margin) << HumanDofNames()[d];
  }
}

TEST(SynthTest, DurationsAndRepeatsLookLikeTheRecordings) {
  const SynthParams p = Small(8, 25);
  const MotionLibrary lib = SynthesizeLibrary(p);
  std::vector<double> durations;
  int repeats = 0;
  int steps = 0;
  for (const MotionClass& c : lib.classes) {
    for (const Trajectory& t : c.trajectories) {
      durations.push_back(t.duration());
      for (int i = 1; i < t.size(); ++i, ++steps) repeats += t.q.col(i) == t.q.col(i - 1);
    }
  }
  std::sort(durations.begin(), durations.end());
  EXPECT_GE(durations.front(), p.min_duration_s);
  EXPECT_LE(durations.back(), p.max_duration_s);
  const double median = durations[durations.size() / 2];
  EXPECT_GT(median, 1.4);
  EXPECT_LT(median, 1.8);
  EXPECT_GT(durations.back() - durations.front(), 0.8);  // trial-to-trial variability
  // The skeleton updates at sensor_rate_hz, frames are saved at frame_rate_hz.
  const double expected = 1.0 - p.sensor_rate_hz / p.frame_rate_hz;
  EXPECT_NEAR(static_cast<double>(repeats) / steps, expected, 0.05);

  SynthParams fresh = p;
  fresh.sensor_hold = false;
  fresh.per_class = 3;
  const MotionLibrary no_hold = SynthesizeLibrary(fresh);
  for (const MotionClass& c : no_hold.classes) {
    for (const Trajectory& t : c.trajectories) {
      for (int i = 1; i < t.size(); ++i) EXPECT_FALSE(t.q.col(i) == t.q.col(i - 1));
    }
  }
}

TEST(SynthTest, MotionsAreSmooth) {
  // Noise-free, fresh frames: bounded speeds and accelerations.
  SynthParams p = Small(9, 10);
  p.noise_scale = 0.0;
  p.sensor_hold = false;
  const MotionLibrary smooth = SynthesizeLibrary(p);
  double max_speed = 0.0;
  double max_acc = 0.0;
  for (const MotionClass& c : smooth.classes) {
    for (const Trajectory& t : c.trajectories) {
      for (int i = 1; i + 1 < t.size(); ++i) {
        const double h0 = t.time(i) - t.time(i - 1);
        const double h1 = t.time(i + 1) - t.time(i);
        if (h0 < 1e-4 || h1 < 1e-4) continue;
        const Eigen::VectorXd v0 = (t.q.col(i) - t.q.col(i - 1)) / h0;
        const Eigen::VectorXd v1 = (t.q.col(i + 1) - t.q.col(i)) / h1;
        max_speed = std::max(max_speed, v1.cwiseAbs().maxCoeff());
        max_acc = std::max(max_acc, ((v1 - v0) / (0.5 * (h0 + h1))).cwiseAbs().maxCoeff());
      }
    }
  }
  EXPECT_LT(max_speed, 5.0);  // rad/s or m/s
  EXPECT_LT(max_acc, 60.0);   // rad/s^2 or m/s^2 (a jump of 0.01 between frames gives ~100)
  EXPECT_GT(max_speed, 0.5);  // they do move

  // With sensor noise and repeats: no jumps between frames.
  const MotionLibrary noisy = SynthesizeLibrary(Small(9, 10));
  double max_jump = 0.0;
  for (const MotionClass& c : noisy.classes) {
    for (const Trajectory& t : c.trajectories) {
      for (int i = 1; i < t.size(); ++i) {
        max_jump = std::max(max_jump, (t.q.col(i) - t.q.col(i - 1)).cwiseAbs().maxCoeff());
      }
    }
  }
  EXPECT_LT(max_jump, 0.25);
}

TEST(SynthTest, HandsEndAtDistinctClassGoals) {
  const SynthParams p = Small(10, 25);
  const std::vector<Eigen::Vector3d> goals = SynthGoals(p);
  ASSERT_EQ(goals.size(), 8u);
  for (std::size_t a = 0; a < goals.size(); ++a) {
    EXPECT_NEAR(goals[a].z(), p.table_height, 1e-12);
    for (std::size_t b = a + 1; b < goals.size(); ++b) {
      EXPECT_GT((goals[a] - goals[b]).norm(), 0.1) << a << " vs " << b;
    }
  }
  const MotionLibrary lib = SynthesizeLibrary(p);
  const HumanModel model;
  for (std::size_t k = 0; k < goals.size(); ++k) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const Trajectory& t : lib.classes[k].trajectories) {
      const Eigen::Vector3d start = model.HandPosition(t.q.col(0));
      const Eigen::Vector3d hand = model.HandPosition(t.q.col(t.size() - 1));
      mean += hand;
      EXPECT_LT((hand - goals[k]).norm(), 0.12) << "class " << k << " " << t.source;
      EXPECT_GT((start - goals[k]).norm(), 0.2) << "class " << k << " " << t.source;
      for (std::size_t m = 0; m < goals.size(); ++m) {
        if (m != k) {
          EXPECT_LT((hand - goals[k]).norm(), (hand - goals[m]).norm()) << t.source;
        }
      }
    }
    mean /= static_cast<double>(lib.classes[k].trajectories.size());
    EXPECT_LT((mean - goals[k]).norm(), 0.02) << "class " << k;
  }
}

TEST(SynthTest, StartPostureCarriesNoClassInformation) {
  // Class means from one library, scored on another (seeded differently).
  const MotionLibrary train = SynthesizeLibrary(Small(100, 25));
  const MotionLibrary test = SynthesizeLibrary(Small(200, 25));
  const double first = NearestMeanAccuracy(
      train, test, [](const Trajectory& t) { return Eigen::VectorXd(t.q.col(0)); });
  const double last = NearestMeanAccuracy(
      train, test, [](const Trajectory& t) { return Eigen::VectorXd(t.q.col(t.size() - 1)); });
  EXPECT_LT(first, 0.30) << "first-posture accuracy (chance 0.125)";
  EXPECT_GT(last, 0.9) << "last-posture accuracy";
}

TEST(SynthTest, WrittenLibrariesReloadWithTheSameValues) {
  const fs::path dir = TestDir("reload");
  const SynthParams p = Small(11, 4);
  const MotionLibrary lib = SynthesizeLibrary(p);
  WriteSyntheticLibrary(lib, dir.string());
  for (const char* layout : {"raw", "compound"}) {
    const std::string marker = ReadText(dir / layout / "SYNTHETIC");
    EXPECT_NE(marker.find("SYNTHETIC"), std::string::npos);
    EXPECT_NE(marker.find("seed=11"), std::string::npos) << marker;
    EXPECT_NE(marker.find("per_class=4"), std::string::npos) << marker;
  }
  std::string header = "t,dt";
  for (const std::string_view n : HumanDofNames()) header += "," + std::string(n);
  const std::string motion0 = ReadText(dir / "raw" / "motion_000.csv");
  EXPECT_EQ(motion0.substr(0, motion0.find('\n')), header);
  const std::string labels = ReadText(dir / "raw" / "labels.csv");
  EXPECT_EQ(labels.substr(0, labels.find('\n')),
            "motion_id,class,traj_in_class,n_frames,duration_s,file");

  const MotionLibrary raw = LoadLibrary((dir / "raw").string());
  EXPECT_TRUE(raw.synthetic);
  ASSERT_EQ(raw.classes.size(), lib.classes.size());
  for (std::size_t k = 0; k < lib.classes.size(); ++k) {
    ASSERT_EQ(raw.classes[k].trajectories.size(), lib.classes[k].trajectories.size());
    for (std::size_t j = 0; j < lib.classes[k].trajectories.size(); ++j) {
      const Trajectory& a = lib.classes[k].trajectories[j];
      const Trajectory& b = raw.classes[k].trajectories[j];
      ASSERT_EQ(a.size(), b.size());
      EXPECT_TRUE(b.timed);
      EXPECT_LT((a.time - b.time).cwiseAbs().maxCoeff(), 1e-9);
      const Eigen::ArrayXXd tol = 1e-8 * a.q.array().abs().max(1.0);
      EXPECT_TRUE(((a.q - b.q).array().abs() <= tol).all()) << a.source;
    }
  }

  const MotionLibrary compound = LoadLibrary((dir / "compound").string());
  EXPECT_TRUE(compound.synthetic);
  ASSERT_EQ(compound.classes.size(), lib.classes.size());
  for (std::size_t k = 0; k < lib.classes.size(); ++k) {
    ASSERT_EQ(compound.classes[k].trajectories.size(), lib.classes[k].trajectories.size());
    for (std::size_t j = 0; j < lib.classes[k].trajectories.size(); ++j) {
      const Trajectory expected = ResampleUniform(lib.classes[k].trajectories[j], 100);
      const Trajectory& b = compound.classes[k].trajectories[j];
      ASSERT_EQ(b.size(), 100);
      const Eigen::ArrayXXd tol = 1e-8 * expected.q.array().abs().max(1.0);
      EXPECT_TRUE(((expected.q - b.q).array().abs() <= tol).all());
    }
  }
  fs::remove_all(dir);
}

TEST(SynthTest, KeypointLibrariesReloadThroughTheFit) {
  const fs::path dir = TestDir("keypoints");
  const SynthParams p = Small(12, 3);
  const MotionLibrary lib = SynthesizeLibrary(p);
  SynthKeypointParams k;
  k.joint_set = "body_25";
  WriteSyntheticKeypointLibrary(lib, dir.string(), k);
  const std::string marker = ReadText(dir / "keypoints" / "SYNTHETIC");
  EXPECT_NE(marker.find("body_25"), std::string::npos) << marker;
  EXPECT_NE(marker.find("seed=12"), std::string::npos) << marker;
  const std::string labels = ReadText(dir / "keypoints" / "labels.csv");
  EXPECT_EQ(labels.substr(0, labels.find('\n')),
            "motion_id,class,traj_in_class,n_frames,duration_s,file,joint_set");
  const std::string motion0 = ReadText(dir / "keypoints" / "motion_000.csv");
  EXPECT_EQ(motion0.rfind("t,Nose_x,Nose_y,Nose_z,Nose_confidence,Neck_x", 0), 0u);

  const MotionLibrary back = LoadLibrary((dir / "keypoints").string());
  EXPECT_TRUE(back.synthetic);
  ASSERT_EQ(back.classes.size(), lib.classes.size());
  ASSERT_EQ(back.keypoint_fits.size(), static_cast<std::size_t>(lib.total_trajectories()));
  for (const KeypointFileFit& f : back.keypoint_fits) {
    EXPECT_EQ(f.joint_set, "body_25");
    EXPECT_EQ(f.fitted, f.frames) << f.file;
    // Coordinates are written to 1 micrometre; the motion model's prior pulls the fit by a
    // fraction of a millimetre.
    EXPECT_LT(f.residual_mean, 1e-3) << f.file;
  }
  const HumanModel model;
  for (std::size_t c = 0; c < lib.classes.size(); ++c) {
    for (std::size_t j = 0; j < lib.classes[c].trajectories.size(); ++j) {
      const Trajectory& a = lib.classes[c].trajectories[j];
      const Trajectory& b = back.classes[c].trajectories[j];
      ASSERT_EQ(a.size(), b.size());
      EXPECT_LT((a.time - b.time).cwiseAbs().maxCoeff(), 1e-6);
      for (int i = 0; i < a.size(); ++i) {
        // Within the motion model's lag behind exact keypoints (the skeleton jumps at each of
        // its 25 Hz updates).
        EXPECT_LT((model.HandPosition(a.q.col(i)) - model.HandPosition(b.q.col(i))).norm(), 5e-3);
      }
    }
  }
  // Noise, dropouts and another size are drawn from the seed; the fit estimates the size.
  k.joint_set = "azure_kinect";
  k.noise_sd = 0.01;
  k.dropout = 0.1;
  k.body_scale = 1.1;
  WriteSyntheticKeypointLibrary(lib, dir.string(), k);
  const MotionLibrary noisy = LoadLibrary((dir / "keypoints").string());
  for (const KeypointFileFit& f : noisy.keypoint_fits) {
    EXPECT_NEAR(f.body_scale, 1.1, 0.03) << f.file;
    EXPECT_GT(f.residual_mean, 0.005) << f.file;
  }
  EXPECT_THROW(WriteSyntheticKeypointLibrary(lib, dir.string(), {"kinect", 0, 0, 1, 1}),
               std::invalid_argument);
  EXPECT_THROW(WriteSyntheticKeypointLibrary(lib, dir.string(), {"body_25", -1, 0, 1, 1}),
               std::invalid_argument);
  fs::remove_all(dir);
}

TEST(SynthTest, RewritingReplacesAPreviousSyntheticLibraryOnly) {
  const fs::path dir = TestDir("rewrite");
  SynthParams p = Small(12, 2);
  p.classes = 4;
  WriteSyntheticLibrary(SynthesizeLibrary(p), dir.string());
  EXPECT_TRUE(fs::exists(dir / "compound" / "compound_3.csv"));
  p.classes = 3;
  WriteSyntheticLibrary(SynthesizeLibrary(p), dir.string());
  EXPECT_FALSE(fs::exists(dir / "compound" / "compound_3.csv"));  // no stale class
  EXPECT_FALSE(fs::exists(dir / "raw" / "motion_007.csv"));
  EXPECT_EQ(LoadLibrary((dir / "compound").string()).classes.size(), 3u);
  for (const fs::directory_entry& e : fs::directory_iterator(dir)) {
    EXPECT_TRUE(e.path().filename() == "raw" || e.path().filename() == "compound") << e.path();
  }

  // A directory of real recordings is never replaced.
  const fs::path other = TestDir("refuse");
  fs::create_directories(other / "raw");
  std::ofstream(other / "raw" / "labels.csv") << "motion_id,class,file\n";
  try {
    WriteSyntheticLibrary(SynthesizeLibrary(p), other.string());
    FAIL() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find((other / "raw").string()), std::string::npos) << e.what();
  }
  EXPECT_EQ(ReadText(other / "raw" / "labels.csv"), "motion_id,class,file\n");
  fs::remove_all(dir);
  fs::remove_all(other);
}

TEST(SynthTest, WriteFailuresNameThePath) {
  const fs::path dir = TestDir("failure");
  const fs::path file = dir / "not_a_dir";
  std::ofstream(file) << "x";
  const MotionLibrary lib = SynthesizeLibrary(Small(13, 1));
  try {
    WriteSyntheticLibrary(lib, file.string());
    FAIL() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(file.string()), std::string::npos) << e.what();
  }
  MotionLibrary empty;
  EXPECT_THROW(WriteSyntheticLibrary(empty, (dir / "out").string()), std::invalid_argument);
  fs::remove_all(dir);
}

TEST(SynthTest, InvalidParamsThrow) {
  auto bad = [](auto edit) {
    SynthParams p = Small(1, 1);
    edit(p);
    return p;
  };
  EXPECT_THROW((void)SynthesizeLibrary(bad([](SynthParams& p) { p.classes = 1; })),
               std::invalid_argument);
  EXPECT_THROW((void)SynthesizeLibrary(bad([](SynthParams& p) { p.per_class = 0; })),
               std::invalid_argument);
  EXPECT_THROW((void)SynthesizeLibrary(bad([](SynthParams& p) { p.frame_rate_hz = 0.0; })),
               std::invalid_argument);
  EXPECT_THROW((void)SynthesizeLibrary(bad([](SynthParams& p) { p.min_duration_s = 4.0; })),
               std::invalid_argument);
  EXPECT_THROW((void)SynthesizeLibrary(bad([](SynthParams& p) { p.reach_far = 2.0; })),
               std::invalid_argument);
  EXPECT_THROW((void)SynthesizeLibrary(bad([](SynthParams& p) { p.rest_mean[10] = 0.3; })),
               std::invalid_argument);
  try {
    (void)SynthGoals(bad([](SynthParams& p) { p.goal_jitter = -1.0; }));
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("goal_jitter"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace foresight::motion
