#pragma once

#include <array>
#include <cstdint>
#include <random>

namespace foresight::planning {

// Standard normal samples from a std::mt19937_64 by the ziggurat method (Marsaglia & Tsang,
// 2000, 128 layers): several times faster than std::normal_distribution, and the same sequence
// on every platform for a given engine state. Each try uses one 64-bit draw: the layer comes from
// its low 7 bits and the signed 32-bit abscissa from its high half, so they do not share bits
// (the correlation Leong et al. 2005 found in the original). Stateless; thread-compatible.
class NormalSampler {
 public:
  [[nodiscard]] double operator()(std::mt19937_64& rng) const {
    int32_t hz = 0;
    int iz = 0;
    Draw(rng, &hz, &iz);
    const Tables& t = tables();
    if (Magnitude(hz) < t.k[iz]) return hz * t.w[iz];
    return Tail(rng, hz, iz);
  }

 private:
  struct Tables {
    std::array<uint32_t, 128> k;
    std::array<double, 128> w;
    std::array<double, 128> f;
  };
  static const Tables& tables();
  static void Draw(std::mt19937_64& rng, int32_t* hz, int* iz) {
    const uint64_t bits = rng();
    *iz = static_cast<int>(bits & 127u);
    *hz = static_cast<int32_t>(static_cast<uint32_t>(bits >> 32));
  }
  static uint32_t Magnitude(int32_t hz) {
    return hz < 0 ? static_cast<uint32_t>(-static_cast<int64_t>(hz)) : static_cast<uint32_t>(hz);
  }
  static double Uniform(std::mt19937_64& rng);  // in (0, 1)
  static double Tail(std::mt19937_64& rng, int32_t hz, int iz);
};

}  // namespace foresight::planning
