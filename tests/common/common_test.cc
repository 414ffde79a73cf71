#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <regex>
#include <string>
#include <vector>

#include "core/common/clock.h"
#include "core/common/hash.h"
#include "core/common/stats.h"
#include "core/common/xml.h"

namespace foresight::common {
namespace {

// The reference generator (Vigna's splitmix64.c) seeded with 0 draws these first three values;
// SplitMix64(x) is its output from state x, so feeding it multiples of the increment replays it.
TEST(SplitMix64, ReplaysTheReferenceSequence) {
  EXPECT_EQ(SplitMix64(0), 0xE220A8397B1DCDAFull);
  EXPECT_EQ(SplitMix64(kSplitMix64Increment), 0x6E789E6AA1B965F4ull);
  EXPECT_EQ(SplitMix64(2 * kSplitMix64Increment), 0x06C45D188009454Full);
}

TEST(XmlEscape, EscapesTheFiveSpecialCharactersAndKeepsEveryOtherByte) {
  EXPECT_EQ(XmlEscape(R"(a<b & "c" > 'd')"), "a&lt;b &amp; &quot;c&quot; &gt; &#39;d&#39;");
  EXPECT_EQ(XmlEscape("plain \xc3\xa9t\xc3\xa9\n"), "plain \xc3\xa9t\xc3\xa9\n");
  EXPECT_EQ(XmlEscape(""), "");
}

TEST(Clock, UtcStampIsIso8601InWholeSecondsAndDurationsAreNonNegative) {
  EXPECT_TRUE(std::regex_match(UtcNowIso8601(), std::regex(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)")));
  const SteadyClock::time_point start = SteadyClock::now();
  EXPECT_GE(SecondsSince(start), 0.0);
  EXPECT_GE(MillisecondsSince(start), 0.0);
  EXPECT_DOUBLE_EQ(Milliseconds(std::chrono::microseconds(2500)), 2.5);
  EXPECT_DOUBLE_EQ(Seconds(std::chrono::milliseconds(1500)), 1.5);
}

TEST(Percentile, InterpolatesBetweenTheNearestOrderStatistics) {
  const std::vector<double> v = {4.0, 1.0, 3.0, 2.0};  // unsorted on purpose
  EXPECT_DOUBLE_EQ(Percentile(v, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(Percentile(v, 1.0), 4.0);
  EXPECT_DOUBLE_EQ(Percentile(v, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(Percentile(v, 0.25), 1.75);  // position 0.75 between 1 and 2
  EXPECT_DOUBLE_EQ(Percentile(v, 2.0), 4.0);    // q clamped to [0, 1]
  EXPECT_DOUBLE_EQ(Percentile({7.0}, 0.99), 7.0);
  EXPECT_TRUE(std::isnan(Percentile({}, 0.5)));
}

TEST(Median, IsTheMiddleValueOrTheMeanOfTheTwoMiddleValues) {
  EXPECT_DOUBLE_EQ(Median({5.0, 1.0, 3.0}), 3.0);
  EXPECT_DOUBLE_EQ(Median({5.0, 1.0, 3.0, 10.0}), 4.0);
  EXPECT_TRUE(std::isnan(Median({})));
  // The same value as the interpolated 0.5-quantile.
  const std::vector<double> v = {0.1, 0.7, 0.2, 0.9, 0.4, 0.3};
  EXPECT_NEAR(Median(v), Percentile(v, 0.5), 1e-15);
}

}  // namespace
}  // namespace foresight::common
