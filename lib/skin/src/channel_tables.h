// Per-channel tables shared by the classifier and the evaluation, so both map a pixel to the same
// look-up table cell (and apply Gray-World gains identically).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

#include "headloc/skin/skin_model.h"

namespace headloc::skin_detail {

// The 8-bit value of v after a gain, rounded and clamped (eq. 7 applied to one channel).
inline uint8_t apply_gain(int v, float gain) {
  const float x = std::round(static_cast<float>(v) * gain);
  return static_cast<uint8_t>(std::clamp(x, 0.0f, 255.0f));
}

// value[v]: the compensated 8-bit value of channel value v; index[v]: its contribution to the
// look-up table index ((b_q << 2k) | (g_q << k) | r_q).
struct ChannelTables {
  std::array<std::array<uint8_t, 256>, 3> value;   // B, G, R
  std::array<std::array<uint32_t, 256>, 3> index;  // B, G, R
};

inline void make_channel_tables(const ChannelGains& gains, int lut_bits, ChannelTables& t) {
  const int shift = 8 - lut_bits;
  const int place[3] = {2 * lut_bits, lut_bits, 0};
  for (int c = 0; c < 3; ++c)
    for (int v = 0; v < 256; ++v) {
      const uint8_t x = apply_gain(v, gains.bgr[static_cast<size_t>(c)]);
      t.value[static_cast<size_t>(c)][static_cast<size_t>(v)] = x;
      t.index[static_cast<size_t>(c)][static_cast<size_t>(v)] = static_cast<uint32_t>(x >> shift)
                                                                << place[c];
    }
}

inline bool unit_gains(const ChannelGains& g) {
  return g.bgr[0] == 1.0f && g.bgr[1] == 1.0f && g.bgr[2] == 1.0f;
}

}  // namespace headloc::skin_detail
