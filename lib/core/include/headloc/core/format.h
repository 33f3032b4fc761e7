// Number formatting shared by every human-readable report and every JSON writer.
#pragma once

#include <string>

namespace headloc {

// Fixed-point with `decimals` digits ("1.50"); "nan"/"inf"/"-inf" for non-finite values.
std::string fixed(double v, int decimals);
// `digits` significant digits, as printf's %g and a default std::ostream write them ("0.25",
// "1e+03"): for values of unknown magnitude in messages.
std::string significant(double v, int digits = 6);
// Fixed-point, but "null" for non-finite values: for JSON text written outside nlohmann.
std::string json_number(double v, int decimals = 3);
// Rounds to `decimals` digits for nlohmann::json values (NaN/inf stay, nlohmann writes null).
double round_to(double v, int decimals);
// "12.3%" from a share in [0, 1] (`decimals` digits after the point).
std::string percent(double share, int decimals = 1);
// "1.500 s", "12.0 ms": seconds given, unit chosen by magnitude (ms below 1 s).
std::string duration_text(double seconds);

}  // namespace headloc
