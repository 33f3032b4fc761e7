#include "headloc/core/format.h"

#include <cmath>
#include <cstdio>

namespace headloc {

std::string fixed(double v, int decimals) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

std::string significant(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return buf;
}

std::string json_number(double v, int decimals) {
  if (!std::isfinite(v)) return "null";
  return fixed(v, decimals);
}

double round_to(double v, int decimals) {
  if (!std::isfinite(v)) return v;
  const double scale = std::pow(10.0, decimals);
  return std::round(v * scale) / scale;
}

std::string percent(double share, int decimals) { return fixed(100.0 * share, decimals) + "%"; }

std::string duration_text(double seconds) {
  if (std::isfinite(seconds) && std::abs(seconds) < 1.0) return fixed(seconds * 1000.0, 1) + " ms";
  return fixed(seconds, 3) + " s";
}

}  // namespace headloc
