#include "core/planning/normal_sampler.h"

#include <cmath>

namespace foresight::planning {
namespace {

constexpr double kR = 3.442619855899;          // start of the tail
constexpr double kArea = 9.91256303526217e-3;  // area of each layer
constexpr double kTwo31 = 2147483648.0;

}  // namespace

const NormalSampler::Tables& NormalSampler::tables() {
  // Immutable after the (thread-safe) first initialisation.
  static const Tables t = [] {
    Tables out{};
    double dn = kR;
    double tn = dn;
    const double q = kArea / std::exp(-0.5 * dn * dn);
    out.k[0] = static_cast<uint32_t>((dn / q) * kTwo31);
    out.k[1] = 0;
    out.w[0] = q / kTwo31;
    out.w[127] = dn / kTwo31;
    out.f[0] = 1.0;
    out.f[127] = std::exp(-0.5 * dn * dn);
    for (int i = 126; i >= 1; --i) {
      dn = std::sqrt(-2.0 * std::log(kArea / dn + std::exp(-0.5 * dn * dn)));
      out.k[i + 1] = static_cast<uint32_t>((dn / tn) * kTwo31);
      tn = dn;
      out.f[i] = std::exp(-0.5 * dn * dn);
      out.w[i] = dn / kTwo31;
    }
    return out;
  }();
  return t;
}

double NormalSampler::Uniform(std::mt19937_64& rng) {
  // 53 random bits, shifted off zero.
  return (static_cast<double>(rng() >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

double NormalSampler::Tail(std::mt19937_64& rng, int32_t hz, int iz) {
  const Tables& t = tables();
  for (;;) {
    const double x = hz * t.w[iz];
    if (iz == 0) {
      // Beyond kR: Marsaglia's exponential rejection from the tail.
      double xt = 0.0;
      double y = 0.0;
      do {
        xt = -std::log(Uniform(rng)) / kR;
        y = -std::log(Uniform(rng));
      } while (y + y < xt * xt);
      return hz > 0 ? kR + xt : -kR - xt;
    }
    if (t.f[iz] + Uniform(rng) * (t.f[iz - 1] - t.f[iz]) < std::exp(-0.5 * x * x)) return x;
    Draw(rng, &hz, &iz);
    if (Magnitude(hz) < t.k[iz]) return hz * t.w[iz];
  }
}

}  // namespace foresight::planning
