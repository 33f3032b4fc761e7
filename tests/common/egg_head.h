// A small head mesh that is not ICT FaceKit topology, written by the tests themselves: an egg
// (a skull 15 cm wide, 23 cm crown to chin, 19 cm deep) with a nose bump in front, texture
// coordinates from longitude and latitude; OBJ in centimetres, +y up, +z forward (the face), as
// scripts/make_egg_head.py writes it (fewer rings). Generated: no one's data.
#pragma once

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

namespace headloc::test {

inline constexpr double kEggHeadHeightM = 0.23;  // crown to chin (--head-height-m)

inline void write_egg_head(const std::filesystem::path& path, bool with_uv = true, int rings = 20,
                           int segments = 28) {
  constexpr double kPi = 3.14159265358979323846;
  std::ofstream out(path);
  out << "# egg head written by headloc's tests (tests/common/egg_head.h)\n";
  for (int i = 0; i <= rings; ++i) {
    const double lat = -kPi / 2 + kPi * i / rings;
    for (int j = 0; j <= segments; ++j) {
      const double lon = -kPi + 2 * kPi * j / segments;
      const double nose =
          2.2 * std::exp(-std::pow((lat + 0.08) / 0.15, 2) - std::pow(lon / 0.2, 2));
      out << "v " << 7.6 * std::cos(lat) * std::sin(lon) << " " << 11.5 * std::sin(lat) << " "
          << 9.6 * std::cos(lat) * std::cos(lon) + nose << "\n";
      if (with_uv) out << "vt " << double(j) / segments << " " << double(i) / rings << "\n";
    }
  }
  const int row = segments + 1;
  const auto corner = [&](int v) {
    return with_uv ? std::to_string(v) + "/" + std::to_string(v) : std::to_string(v);
  };
  for (int i = 0; i < rings; ++i) {
    for (int j = 0; j < segments; ++j) {
      const int a0 = i * row + j + 1, b0 = a0 + 1, a1 = a0 + row, b1 = b0 + row;
      out << "f " << corner(a0) << " " << corner(b0) << " " << corner(b1) << "\n";
      out << "f " << corner(a0) << " " << corner(b1) << " " << corner(a1) << "\n";
    }
  }
}

}  // namespace headloc::test
