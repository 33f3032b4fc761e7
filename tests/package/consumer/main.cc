// Uses headloc::core (stats) and headloc::monitor (its config parser, which needs yaml-cpp: a
// link error here means the installed package does not carry the libraries' own dependencies).
#include <iostream>
#include <vector>

#include "headloc/core/error.h"
#include "headloc/core/stats.h"
#include "headloc/monitor/config.h"

int main() {
  try {
    headloc::parse_monitor_config("zones: [", "cell.yml");
    return 1;  // malformed YAML must throw
  } catch (const headloc::Error& e) {
    std::cout << "config error: " << e.what() << "\n";
  }
  const std::vector<double> v = {3.0, 1.0, 2.0};
  std::cout << "median " << headloc::median(v) << "\n";
  return headloc::median(v) == 2.0 ? 0 : 1;
}
