#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <zlib.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <random>
#include <stdexcept>
#include <thread>

#include "core/common/cancel.h"
#include "core/model/bundle.h"
#include "core/model/recognizer.h"
#include "core/model/training.h"
#include "core/motion/library.h"
#include "core/prediction/classifier.h"
#include "tests/testing/malloc_counter.h"
#include "tests/testing/temp_dir.h"

namespace foresight::model {
namespace {

using foresight::testing::DataDir;
using foresight::testing::TempDir;
using ::testing::HasSubstr;

// A small two-class library: the right arm swings forward (class 0) or sideways (class 1) from a
// common rest posture, with trial-to-trial noise.
motion::MotionLibrary TinyLibrary(int per_class = 6, uint64_t seed = 3) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.01);
  motion::MotionLibrary lib;
  lib.path = "tiny";
  const Eigen::VectorXd rest = (Eigen::VectorXd(12) << -0.18, -1.83, 0.76, 1.25, 0.1, 0.03, 0.0,
                                1.33, -0.18, -0.37, 0.1, 0.4)
                                   .finished();
  for (int c = 0; c < 2; ++c) {
    motion::MotionClass mc;
    mc.name = "class_" + std::to_string(c);
    for (int n = 0; n < per_class; ++n) {
      motion::Trajectory t;
      t.time = Eigen::VectorXd::LinSpaced(100, 0, 99);
      t.q.resize(12, 100);
      for (int i = 0; i < 100; ++i) {
        const double s = i / 99.0;
        const double phase = s * s * s * (10 - 15 * s + 6 * s * s);  // minimum jerk
        Eigen::VectorXd q = rest;
        q(7) -= 0.8 * phase;                    // shoulder X: raise the arm
        q(8) += (c == 0 ? 0.6 : -0.4) * phase;  // shoulder Z: forward or sideways
        q(11) += 0.5 * phase;                   // elbow
        for (int d = 0; d < 12; ++d) q(d) += noise(rng);
        t.q.col(i) = q;
      }
      t.source = mc.name + " #" + std::to_string(n);
      mc.trajectories.push_back(t);
    }
    lib.classes.push_back(mc);
  }
  return lib;
}

TrainingParams SmallParams() {
  TrainingParams p;
  p.gmm.components = 4;
  p.gmm.seed = 11;
  p.threads = 2;
  return p;
}

TEST(Training, ProducesOneConsistentModelPerClass) {
  const motion::MotionLibrary lib = TinyLibrary();
  const std::shared_ptr<const MotionModel> m = TrainMotionModel(lib, SmallParams());
  ASSERT_EQ(m->num_classes(), 2);
  for (int c = 0; c < 2; ++c) {
    const ClassModel& cm = m->classes()[c];
    EXPECT_EQ(cm.gmm->dim(), 13);
    EXPECT_EQ(cm.gmm->components(), 4);
    EXPECT_EQ(cm.stats.trajectories_used, 6);
    EXPECT_EQ(cm.stats.samples, 600);
    EXPECT_TRUE(std::isfinite(cm.stats.mean_log_likelihood));
    EXPECT_FALSE(cm.swept_volume->empty());
    ASSERT_EQ(cm.regressed_q.rows(), 12);
    // The regressed motion follows the class mean: start near rest, end near the class goal.
    Eigen::VectorXd mean_start = Eigen::VectorXd::Zero(12), mean_end = Eigen::VectorXd::Zero(12);
    for (const motion::Trajectory& t : lib.classes[c].trajectories) {
      mean_start += t.q.col(0) / 6.0;
      mean_end += t.q.col(99) / 6.0;
    }
    EXPECT_LT((cm.regressed_q.col(0) - mean_start).cwiseAbs().maxCoeff(), 0.05) << c;
    EXPECT_LT((cm.regressed_q.col(cm.regressed_q.cols() - 1) - mean_end).cwiseAbs().maxCoeff(),
              0.05)
        << c;
  }
  // Forward and sideways reaches sweep different voxels.
  EXPECT_NE(*m->classes()[0].swept_volume, *m->classes()[1].swept_volume);
}

TEST(Training, IsDeterministicForASeedWhateverTheThreadCount) {
  const motion::MotionLibrary lib = TinyLibrary();
  TrainingParams one = SmallParams();
  one.threads = 1;
  const std::string a = SerializeBundle(*TrainMotionModel(lib, one));
  const std::string b = SerializeBundle(*TrainMotionModel(lib, SmallParams()));
  // Bundles hold timing and creation fields; compare the models instead.
  const auto ma = ParseBundle(a), mb = ParseBundle(b);
  for (int c = 0; c < 2; ++c) {
    EXPECT_EQ(ma->classes()[c].gmm->means(), mb->classes()[c].gmm->means());
    EXPECT_EQ(ma->classes()[c].regressed_q, mb->classes()[c].regressed_q);
    EXPECT_EQ(*ma->classes()[c].swept_volume, *mb->classes()[c].swept_volume);
  }
}

TEST(Training, RefusesBadParamsAndTooSmallClasses) {
  const motion::MotionLibrary lib = TinyLibrary(1);
  TrainingParams p = SmallParams();
  p.samples_per_trajectory = 1;
  EXPECT_THROW((void)TrainMotionModel(lib, p), std::invalid_argument);
  p = SmallParams();
  p.gmm.components = 500;  // more than the 100 postures of a one-trajectory class
  EXPECT_THROW((void)TrainMotionModel(lib, p), std::invalid_argument);
  motion::MotionLibrary one_class = lib;
  one_class.classes.pop_back();
  EXPECT_THROW((void)TrainMotionModel(one_class, SmallParams()), std::invalid_argument);
}

// Training memory once grew with trajectories x samples_per_trajectory past any bound; a server
// refuses a library by this estimate before training it, so it must bound what training takes.
TEST(Training, TheMemoryEstimateBoundsTheMeasuredPeak) {
  const motion::MotionLibrary lib = TinyLibrary(20);
  for (const int components : {4, 20}) {
    TrainingParams p = SmallParams();
    p.gmm.components = components;
    p.samples_per_trajectory = 400;
    p.threads = 1;
    const std::vector<int64_t> per_class = {20, 20};
    const double estimate = EstimateTrainingBytes(per_class, p);
    foresight::testing::MallocCounter counter;
    const auto trained = TrainMotionModel(lib, p);
    ASSERT_EQ(trained->num_classes(), 2);
    if (!foresight::testing::MallocCounter::supported()) continue;  // ASan owns malloc
    const double peak = static_cast<double>(counter.peak_bytes());
    EXPECT_LE(peak, estimate) << components << " components";
    // Tight enough to admit what fits: within a small factor of the real peak.
    EXPECT_GE(peak, estimate / 6.0) << components << " components";
    RecordProperty("peak_over_estimate_k" + std::to_string(components),
                   std::to_string(peak / estimate));
  }
  // It grows with what grows the work, and counts the classes fitted at once.
  TrainingParams p = SmallParams();
  p.threads = 1;
  const double one = EstimateTrainingBytes({100, 10}, p);
  p.samples_per_trajectory *= 10;
  EXPECT_DOUBLE_EQ(EstimateTrainingBytes({100, 10}, p), 10.0 * one);
  p.threads = 2;
  EXPECT_DOUBLE_EQ(EstimateTrainingBytes({100, 10}, p), 11.0 * one);
}

TEST(Training, ARaisedCancelFlagStopsTheRun) {
  const motion::MotionLibrary lib = TinyLibrary();
  TrainingParams p = SmallParams();
  std::atomic<bool> cancel{true};
  p.cancel = &cancel;
  EXPECT_THROW((void)TrainMotionModel(lib, p), foresight::Cancelled);
  // Raised during a long fit: the run ends within one EM iteration.
  cancel = false;
  p.gmm.components = 60;
  p.samples_per_trajectory = 2000;
  p.gmm.max_iterations = 100000;
  p.gmm.min_iterations = 100000;  // EM would run on and on
  std::thread raiser([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    cancel = true;
  });
  EXPECT_THROW((void)TrainMotionModel(lib, p), foresight::Cancelled);
  raiser.join();
}

TEST(Training, AGridBeyondTheModelLimitIsRefusedBeforeAnyFit) {
  TrainingParams p = SmallParams();
  p.auto_grid = false;
  p.grid.voxel_size = 0.01;
  p.grid.dims = Eigen::Vector3i(400, 400, 200);  // 3.2e7 voxels
  EXPECT_THAT([&] { (void)TrainMotionModel(TinyLibrary(), p); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("more than the limit")));
}

TEST(Training, AutomaticTimeScaleMatchesDofSpread) {
  const motion::MotionLibrary lib = TinyLibrary();
  const double a = AutomaticTimeScale(lib, 100);
  const Eigen::MatrixXd data = ClassTrainingData(lib.classes[0], 100, a);
  EXPECT_DOUBLE_EQ(data(0, 99), 99 * a);
  EXPECT_GT(a, 0.0);
  EXPECT_LT(a * std::sqrt((100.0 * 100.0 - 1) / 12.0), 1.0);  // time spread ~ a joint's, not 29
}

class BundleTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { model_ = TrainMotionModel(TinyLibrary(), SmallParams()); }
  static void TearDownTestSuite() { model_.reset(); }
  static std::shared_ptr<const MotionModel> model_;
};
std::shared_ptr<const MotionModel> BundleTest::model_;

TEST_F(BundleTest, RoundTripsExactly) {
  const std::string bytes = SerializeBundle(*model_);
  const std::shared_ptr<const MotionModel> back = ParseBundle(bytes);
  EXPECT_EQ(SerializeBundle(*back), bytes);
  EXPECT_EQ(back->grid(), model_->grid());
  EXPECT_EQ(back->info().time_scale, model_->info().time_scale);
  for (int c = 0; c < 2; ++c) {
    EXPECT_EQ(back->classes()[c].gmm->covariances(), model_->classes()[c].gmm->covariances());
    EXPECT_EQ(*back->classes()[c].swept_volume, *model_->classes()[c].swept_volume);
  }
}

TEST_F(BundleTest, StoresTheClassifierGmmsAndSettings) {
  const std::shared_ptr<const MotionModel> back = ParseBundle(SerializeBundle(*model_));
  const ClassifierConfig& k = back->info().classifier;
  EXPECT_EQ(k.relative_dofs, DefaultRelativeDofs());
  EXPECT_DOUBLE_EQ(k.time_scale, 1.0);
  EXPECT_GT(model_->info().classifier.progress_step, 0.0) << "measured on the library";
  EXPECT_GT(model_->info().classifier.chain.nominal_postures, 0.0) << "measured on the library";
  EXPECT_GT(model_->info().classifier.speed.index_rate, 0.0) << "measured on the library";
  EXPECT_DOUBLE_EQ(k.progress_step, model_->info().classifier.progress_step);
  EXPECT_DOUBLE_EQ(k.outlier_weight, ClassifierConfig().outlier_weight);
  EXPECT_GT(k.outlier_weight, 0.0) << "trained bundles use the outlier model";
  EXPECT_TRUE(k.outlier_per_hypothesis);
  EXPECT_FALSE(k.outlier_per_class);
  EXPECT_EQ(k.calibration_key, ClassifierConfig().calibration_key);
  EXPECT_EQ(k.calibration_loss, ClassifierConfig().calibration_loss);
  EXPECT_TRUE(back->info().calibration.calibrated) << "trained models are calibrated";
  EXPECT_EQ(back->info().calibration.knot_scales, model_->info().calibration.knot_scales);
  for (int c = 0; c < 2; ++c) {
    ASSERT_TRUE(back->classes()[c].classifier_gmm);
    EXPECT_EQ(back->classes()[c].classifier_gmm->means(),
              model_->classes()[c].classifier_gmm->means());
  }
  // A class without its classifier GMM is refused.
  std::vector<ClassModel> classes = model_->classes();
  classes[1].classifier_gmm = nullptr;
  EXPECT_THROW(MotionModel(model_->info(), model_->human_model().params(), model_->grid(), classes),
               std::invalid_argument);
  // So is a classifier whose measured settings were never measured.
  ModelInfo unmeasured = model_->info();
  unmeasured.classifier.speed.index_rate = 0.0;
  EXPECT_THROW(
      MotionModel(unmeasured, model_->human_model().params(), model_->grid(), model_->classes()),
      std::invalid_argument);
}

// The bundle's payload with `edit` applied, re-framed with a valid length and checksum.
std::string EditedBundle(const std::string& bytes, const std::function<void(nlohmann::json&)>& edit,
                         uint32_t version = kBundleFormatVersion) {
  nlohmann::json doc = nlohmann::json::from_cbor(bytes.begin() + 24, bytes.end());
  edit(doc);
  const std::vector<uint8_t> payload = nlohmann::json::to_cbor(doc);
  std::string out = bytes.substr(0, 24);
  for (int i = 0; i < 4; ++i) out[8 + i] = static_cast<char>((version >> (8 * i)) & 0xff);
  for (int i = 0; i < 8; ++i) out[12 + i] = static_cast<char>((payload.size() >> (8 * i)) & 0xff);
  const uint32_t crc = static_cast<uint32_t>(
      crc32(crc32(0L, Z_NULL, 0), payload.data(), static_cast<uInt>(payload.size())));
  for (int i = 0; i < 4; ++i) out[20 + i] = static_cast<char>((crc >> (8 * i)) & 0xff);
  out.append(reinterpret_cast<const char*>(payload.data()), payload.size());
  return out;
}

// Every classifier setting and the calibration are required: a bundle missing one (as those of
// the earlier format were) is refused with the field's path, and the earlier format version is
// refused as a whole.
TEST_F(BundleTest, RefusesBundlesMissingClassifierFields) {
  const std::string bytes = SerializeBundle(*model_);
  EXPECT_EQ(SerializeBundle(*ParseBundle(EditedBundle(bytes, [](nlohmann::json&) {}))), bytes);
  for (const char* key : {"relative_dofs", "time_scale", "scorer", "progress_step",
                          "outlier_weight", "hand_weight", "calibration_key", "frame_period"}) {
    const std::string edited =
        EditedBundle(bytes, [&](nlohmann::json& doc) { doc["info"]["classifier"].erase(key); });
    try {
      (void)ParseBundle(edited);
      ADD_FAILURE() << "a bundle without classifier." << key << " must be refused";
    } catch (const std::invalid_argument& e) {
      EXPECT_THAT(e.what(), HasSubstr(key));
    }
  }
  const std::string no_calibration =
      EditedBundle(bytes, [](nlohmann::json& doc) { doc["info"].erase("calibration"); });
  EXPECT_THROW((void)ParseBundle(no_calibration), std::invalid_argument);
  const std::string no_gmm =
      EditedBundle(bytes, [](nlohmann::json& doc) { doc["classes"][0].erase("classifier_gmm"); });
  EXPECT_THROW((void)ParseBundle(no_gmm), std::invalid_argument);
  const std::string bad_scorer = EditedBundle(
      bytes, [](nlohmann::json& doc) { doc["info"]["classifier"]["scorer"] = "fast"; });
  try {
    (void)ParseBundle(bad_scorer);
    ADD_FAILURE() << "an unknown scorer must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("\"chain\", \"speed\", \"both\""));
  }
  try {
    (void)ParseBundle(EditedBundle(
        bytes, [](nlohmann::json&) {}, 1));
    ADD_FAILURE() << "format version 1 must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("version 1"));
  }
}

// The one training function calibrates the served classifier unless told not to, and its
// calibration is the one CalibrateClassifier fits for the uncalibrated model on the same library.
TEST(Training, CalibratesTheServedClassifierUnlessToldNot) {
  const motion::MotionLibrary lib = TinyLibrary(4);
  TrainingParams p = SmallParams();
  const std::shared_ptr<const MotionModel> served = TrainMotionModel(lib, p);
  p.classifier.calibrate = false;
  const std::shared_ptr<const MotionModel> plain = TrainMotionModel(lib, p);
  EXPECT_TRUE(served->info().calibration.calibrated);
  EXPECT_FALSE(plain->info().calibration.calibrated);
  EXPECT_FALSE(ClassifierFromModel(*plain)->calibration.calibrated);
  const prediction::Calibration again = CalibrateClassifier(*plain, lib, 1);
  EXPECT_EQ(again.knot_postures, served->info().calibration.knot_postures);
  EXPECT_EQ(again.knot_scales, served->info().calibration.knot_scales);
  EXPECT_EQ(again.knot_mixes, served->info().calibration.knot_mixes);
  EXPECT_EQ(again.key, prediction::CalibrationKey::kProgress);
  EXPECT_EQ(ClassifierFromModel(*served)->calibration.knot_scales, again.knot_scales);
  // Calibration needs two trajectories per class to hold one out.
  TrainingParams calibrating = SmallParams();
  calibrating.gmm.components = 2;
  try {
    (void)TrainMotionModel(TinyLibrary(1), calibrating);
    ADD_FAILURE() << "calibrating on one trajectory per class must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr(">= 2 trajectories per class"));
  }
}

TEST_F(BundleTest, StoresTheHandExpert) {
  const ClassifierConfig defaults;
  ASSERT_GT(defaults.hand_weight, 0.0) << "trained bundles carry the hand expert";
  EXPECT_DOUBLE_EQ(model_->info().classifier.hand_weight, defaults.hand_weight);
  const std::shared_ptr<const MotionModel> back = ParseBundle(SerializeBundle(*model_));
  EXPECT_DOUBLE_EQ(back->info().classifier.hand_weight, defaults.hand_weight);
  for (int c = 0; c < 2; ++c) {
    ASSERT_TRUE(model_->classes()[c].hand_gmm);
    EXPECT_EQ(model_->classes()[c].hand_gmm->dim(), 4);
    EXPECT_EQ(model_->classes()[c].hand_gmm->components(), defaults.hand_components);
    ASSERT_TRUE(back->classes()[c].hand_gmm);
    EXPECT_EQ(back->classes()[c].hand_gmm->means(), model_->classes()[c].hand_gmm->means());
    EXPECT_EQ(back->classes()[c].hand_gmm->covariances(),
              model_->classes()[c].hand_gmm->covariances());
  }
  // A weight without a hand GMM in every class, or a hand GMM of the wrong shape, is refused.
  std::vector<ClassModel> classes = model_->classes();
  classes[1].hand_gmm = nullptr;
  try {
    const MotionModel refused(model_->info(), model_->human_model().params(), model_->grid(),
                              classes);
    ADD_FAILURE() << "a hand weight without hand GMMs must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("no hand GMM"), std::string::npos) << e.what();
  }
  ModelInfo off = model_->info();
  off.classifier.hand_weight = 0.0;
  EXPECT_NO_THROW(MotionModel(off, model_->human_model().params(), model_->grid(), classes));
  classes[1].hand_gmm = model_->classes()[1].classifier_gmm;
  EXPECT_THROW(MotionModel(off, model_->human_model().params(), model_->grid(), classes),
               std::invalid_argument);
}

TEST(Training, HandExpertIsOptionalAndValidated) {
  const motion::MotionLibrary lib = TinyLibrary(3);
  TrainingParams p = SmallParams();
  p.classifier.hand_weight = 0.0;
  const std::shared_ptr<const MotionModel> without = TrainMotionModel(lib, p);
  EXPECT_EQ(without->info().classifier.hand_weight, 0.0);
  EXPECT_FALSE(without->classes()[0].hand_gmm);
  for (const double bad :
       {-0.5, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    p.classifier.hand_weight = bad;
    EXPECT_THROW((void)TrainMotionModel(lib, p), std::invalid_argument) << bad;
  }
  p = SmallParams();
  p.classifier.hand_components = 0;
  EXPECT_THROW((void)TrainMotionModel(lib, p), std::invalid_argument);
}

TEST(Training, HandTrainingDataIsTheHandDisplacementOfEveryResampledPosture) {
  const motion::MotionLibrary lib = TinyLibrary(3);
  const Eigen::MatrixXd plain = ClassTrainingData(lib.classes[0], 100, 1.0);
  const Eigen::MatrixXd hand = HandTrainingData(lib.classes[0], 100, 2.0);
  ASSERT_EQ(hand.rows(), 4);
  ASSERT_EQ(hand.cols(), plain.cols());
  for (int t = 0; t < 3; ++t) {
    const Eigen::Vector3d first = hand.block(1, Eigen::Index{t} * 100, 3, 1);
    EXPECT_EQ(first, Eigen::Vector3d::Zero()) << "trajectory " << t;
    for (const int i : {0, 37, 99}) {
      const Eigen::Index col = Eigen::Index{t} * 100 + i;
      EXPECT_DOUBLE_EQ(hand(0, col), 2.0 * i);
      const Eigen::Vector3d expected = prediction::HandDisplacementFeature(
          plain.block(1, col, motion::kHumanDof, 1),
          plain.block(1, Eigen::Index{t} * 100, motion::kHumanDof, 1));
      const Eigen::Vector3d got = hand.block(1, col, 3, 1);
      EXPECT_EQ(got, expected) << "column " << col;
    }
  }
}

TEST(Training, RelativeFeaturesStartAtZero) {
  const motion::MotionLibrary lib = TinyLibrary(3);
  const Eigen::MatrixXd plain = ClassTrainingData(lib.classes[0], 100, 1.0);
  const Eigen::MatrixXd rel = ClassTrainingData(lib.classes[0], 100, 1.0, {0, 2});
  for (int t = 0; t < 3; ++t) {
    for (int i = 0; i < 100; ++i) {
      const Eigen::Index col = Eigen::Index{t} * 100 + i;
      const Eigen::Index first = Eigen::Index{t} * 100;
      EXPECT_DOUBLE_EQ(rel(1 + 0, col), plain(1 + 0, col) - plain(1 + 0, first));
      EXPECT_DOUBLE_EQ(rel(1 + 2, col), plain(1 + 2, col) - plain(1 + 2, first));
      EXPECT_DOUBLE_EQ(rel(1 + 1, col), plain(1 + 1, col));
      EXPECT_DOUBLE_EQ(rel(0, col), plain(0, col));
    }
    EXPECT_EQ(rel(1, Eigen::Index{t} * 100), 0.0);
  }
}

TEST_F(BundleTest, EveryTruncationIsRefusedWithAMessage) {
  const std::string bytes = SerializeBundle(*model_);
  // Every prefix in the header, then a spread of lengths through the payload.
  for (size_t len = 0; len < bytes.size(); len += (len < 64 ? 1 : 97)) {
    try {
      (void)ParseBundle(bytes.substr(0, len), "m.fsb");
      ADD_FAILURE() << "accepted a bundle truncated to " << len << " bytes";
    } catch (const std::invalid_argument& e) {
      EXPECT_THAT(e.what(), HasSubstr("m.fsb: "));
    }
  }
}

TEST_F(BundleTest, CorruptionIsDetected) {
  const std::string bytes = SerializeBundle(*model_);
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x10;
  EXPECT_THROW(
      {
        try {
          (void)ParseBundle(flipped);
        } catch (const std::invalid_argument& e) {
          EXPECT_THAT(e.what(), HasSubstr("checksum mismatch"));
          throw;
        }
      },
      std::invalid_argument);
  std::string magic = bytes;
  magic[0] = 'X';
  EXPECT_THROW((void)ParseBundle(magic), std::invalid_argument);
  std::string version = bytes;
  version[8] = 99;
  try {
    (void)ParseBundle(version);
    ADD_FAILURE() << "accepted another format version";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("format version 99 is not supported"));
  }
  EXPECT_THROW((void)ParseBundle(bytes + "x"), std::invalid_argument);
}

// A finite value far beyond any model's (a GMM mean of 1e200) would make every class score -inf
// in every session of the model.
TEST_F(BundleTest, MagnitudesBeyondAnyModelAreRefused) {
  std::vector<ClassModel> classes = model_->classes();
  const prediction::Gmm& g = *classes[0].gmm;
  Eigen::MatrixXd means = g.means();
  means(3, 0) = 1e200;
  classes[0].gmm = std::make_shared<const prediction::Gmm>(g.weights(), means, g.covariances());
  const MotionModel absurd(model_->info(), model_->human_model().params(), model_->grid(), classes);
  EXPECT_THAT([&] { (void)ParseBundle(SerializeBundle(absurd), "absurd.fsb"); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  ::testing::AllOf(HasSubstr("absurd.fsb"), HasSubstr("beyond +-1e12"))));
}

TEST_F(BundleTest, WritesAtomicallyAndReadsBack) {
  TempDir dir;
  const std::string path = dir.File("m.fsb");
  WriteBundleFile(*model_, path);
  EXPECT_EQ(SerializeBundle(*ReadBundleFile(path)), SerializeBundle(*model_));
  // Only the bundle is left: no temporary file.
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) {
    (void)e;
    ++files;
  }
  EXPECT_EQ(files, 1);
  // A write that cannot happen leaves the old file untouched.
  EXPECT_THROW(WriteBundleFile(*model_, dir.File("missing/dir/m.fsb")), std::runtime_error);
  EXPECT_EQ(SerializeBundle(*ReadBundleFile(path)), SerializeBundle(*model_));
  EXPECT_THROW((void)ReadBundleFile(dir.File("nope.fsb")), std::invalid_argument);
}

TEST(RealData, Rafi8TrainsWithTheCorruptTrajectorySkipped) {
  const std::string dir = DataDir("rafi8");
  if (dir.empty()) GTEST_SKIP() << "real recordings not present at " << FORESIGHT_DATA_DIR;
  const motion::MotionLibrary lib = motion::LoadLibrary(dir);
  TrainingParams p;
  p.gmm.seed = 1;
  const std::shared_ptr<const MotionModel> m = TrainMotionModel(lib, p);
  ASSERT_EQ(m->num_classes(), 8);
  for (int c = 0; c < 8; ++c) {
    const ClassTrainingStats& s = m->classes()[c].stats;
    EXPECT_EQ(s.trajectories_used, 25);
    EXPECT_EQ(s.trajectories_skipped, c == 6 ? 1 : 0);
    // The peer (scikit-learn, reg_covar 1e-4) reaches ~20.5 nats per posture on rafi8.
    EXPECT_GT(s.mean_log_likelihood, 15.0) << c;
    EXPECT_GT(m->classes()[c].swept_volume->size(), 50) << c;
  }
}

}  // namespace
}  // namespace foresight::model
