// exp written so that a vectorising compiler makes SIMD of a loop around it: no call, no branch.
// exp(a) = 2^k p(r), k = round(a / ln 2), r = a - k ln 2 in [-ln2/2, ln2/2], p the Taylor
// polynomial of degree kDegree (error below an ulp there) by Estrin's scheme, whose dependency
// chain is log2(kDegree) deep instead of kDegree (Horner's); 2^k is built in the bits. The
// argument must lie in [-kLimit, kLimit] (2^k then stays a normal number); clamp it in a loop
// of its own, since an FP comparison in a loop keeps gcc from vectorising it (under the default
// -ftrapping-math). FoldedValue evaluates with it, and xtfc_export writes the same constants
// into its C.

#ifndef XTFC_SRC_INLINE_EXP_H_
#define XTFC_SRC_INLINE_EXP_H_

#include <cstdint>
#include <cstring>

namespace xtfc {
namespace internal {

template <typename T>
struct InlineExp;

template <>
struct InlineExp<double> {
  using Bits = std::uint64_t;
  static constexpr double kLimit = 708.0;
  static constexpr double kMagic = 6755399441055744.0;  // 1.5 * 2^52: adding it rounds to integers
  static constexpr double kLog2e = 1.4426950408889634;
  // ln 2 in two parts, the first with trailing zero bits so that k * kLn2Hi is exact.
  static constexpr double kLn2Hi = 6.93147180369123816490e-01;
  static constexpr double kLn2Lo = 1.90821492927058770002e-10;
  static constexpr int kDegree = 13;
  static constexpr int kMantissaBits = 52;
  static constexpr Bits kOne = 0x3ff0000000000000ull;
};

template <>
struct InlineExp<float> {
  using Bits = std::uint32_t;
  static constexpr float kLimit = 87.0f;
  static constexpr float kMagic = 12582912.0f;  // 1.5 * 2^23
  static constexpr float kLog2e = 1.44269504f;
  static constexpr float kLn2Hi = 6.93359375e-01f;
  static constexpr float kLn2Lo = -2.12194440e-04f;
  static constexpr int kDegree = 7;
  static constexpr int kMantissaBits = 23;
  static constexpr Bits kOne = 0x3f800000u;
};

// 1 / k!, the polynomial's coefficients.
constexpr double ExpCoefficient(int k) {
  double factorial = 1;
  for (int i = 2; i <= k; ++i) factorial *= i;
  return 1.0 / factorial;
}

// exp(a) for double a in [-708, 708].
inline double ExpInRange(double a) {
  using E = InlineExp<double>;
  const double shifted = a * E::kLog2e + E::kMagic;
  const double k = shifted - E::kMagic;
  const double r = (a - k * E::kLn2Hi) - k * E::kLn2Lo;
  const double r2 = r * r, r4 = r2 * r2, r8 = r4 * r4;
  constexpr auto c = ExpCoefficient;
  static_assert(E::kDegree == 13, "the scheme below is written for degree 13");
  const double p =
      (((c(0) + r * c(1)) + r2 * (c(2) + r * c(3))) +
       r4 * ((c(4) + r * c(5)) + r2 * (c(6) + r * c(7)))) +
      r8 * (((c(8) + r * c(9)) + r2 * (c(10) + r * c(11))) + r4 * (c(12) + r * c(13)));
  // The low bits of shifted hold k; shifted into the exponent field they make 2^k.
  E::Bits bits;
  std::memcpy(&bits, &shifted, sizeof(bits));
  bits = (bits << E::kMantissaBits) + E::kOne;
  double scale;
  std::memcpy(&scale, &bits, sizeof(scale));
  return scale * p;
}

}  // namespace internal
}  // namespace xtfc

#endif  // XTFC_SRC_INLINE_EXP_H_
