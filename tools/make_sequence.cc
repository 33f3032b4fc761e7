// monitor-make-sequence: renders one scenario family of the monitor's sequence evaluation
// (lib/testing sequence_families.h) into a replay folder with truth.csv, and prints the hazard
// point for the config. `--list` prints the families. `--commissioning` prints the YAML a config
// appends for the family's commissioned cell (its machine volumes from the family's geometry, with
// the restart interlock they need; nothing for a family without machine parts) and, on stderr,
// the operator's resets of the start-up procedure (--hold-time-s: the config's hold time).
//
//   monitor-make-sequence --family walkin --seed 1 --seconds 10 --out DIR [--empty]
//                         [--ellipsoid-heads | --head-mesh FILE.obj[.gz] [--head-texture IMG]]
// People wear ICT FaceKit mesh heads (data/heads) unless --ellipsoid-heads, or every person the
// one mesh of --head-mesh (any OBJ, e.g. a scanned head; scaled to each person's head height).
// Prints the render time per frame (ms, median over the frames) on stderr.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "common/cli.h"
#include "common/head_mesh_args.h"
#include "headloc/core/error.h"
#include "headloc/core/stats.h"
#include "headloc/core/timer.h"
#include "headloc/testing/sequence_families.h"

namespace fs = std::filesystem;
using namespace headloc;

int main(int argc, char** argv) {
  try {
    SequenceOptions o;
    app::HeadMeshArgs mesh_args;
    std::string out, size = "640x480";
    double margin_m = 0.15, hold_s = 0.3;
    app::po::options_description desc("options");
    desc.add_options()("help,h", "show this help")("list", "print the families and exit")(
        "family", app::po::value(&o.family)->default_value(o.family), "the family to render")(
        "commissioning",
        "print the YAML of the family's commissioned cell (machine_volumes and "
        "restart_interlock; empty without machine parts) and exit")(
        "margin-m", app::po::value(&margin_m)->default_value(margin_m),
        "--commissioning: the margin around each part's swept space, metres")(
        "reset-frames",
        "print the replay frames of the operator's resets with machine volumes (the first at "
        "once, the second after the start-up FAULT's hold) and exit")(
        "hold-time-s", app::po::value(&hold_s)->default_value(hold_s),
        "--reset-frames: the config's hold_time_s")(
        "seed", app::po::value(&o.seed)->default_value(o.seed),
        "varies paths, faces, clothes, noise, the bump")(
        "seconds", app::po::value(&o.seconds)->default_value(o.seconds), "length at 30 fps")(
        "size", app::po::value(&size)->default_value(size), "WIDTHxHEIGHT")(
        "empty", "the family's cell without people or effects (to learn the background)")(
        "realistic",
        "pass every frame through a webcam-strength camera chain (lens and rig "
        "error, noise, Bayer, JPEG; lib/testing sensor_effects.h)")(
        "ellipsoid-heads", "ellipsoid heads wearing face photos instead of mesh heads")(
        "out", app::po::value(&out), "the replay folder to write (must not exist)");
    app::add_head_mesh_options(desc, mesh_args);
    app::po::variables_map vm;
    if (!app::parse_command_line(argc, argv, desc, vm,
                                 "monitor-make-sequence --family F --out DIR [options]"))
      return 0;
    if (vm.count("list")) {
      for (const SequenceFamily& f : sequence_families())
        std::printf("%-16s %-5s %s\n", f.name.c_str(), f.safe ? "safe" : (f.faults ? "fault" : ""),
                    f.what.c_str());
      return 0;
    }
    if (vm.count("commissioning")) {
      std::fputs(family_commissioning_yaml(o.family, margin_m).c_str(), stdout);
      return 0;
    }
    if (vm.count("reset-frames")) {
      if (family_machine_volumes(o.family).empty()) return 0;  // no volumes: no reset procedure
      std::string line;
      for (std::uint64_t f : commissioning_reset_frames(hold_s))
        line += (line.empty() ? "" : " ") + std::to_string(f);
      std::printf("%s\n", line.c_str());
      return 0;
    }
    if (out.empty()) throw OptionError("--out is required (see --help)");
    if (fs::exists(out)) throw OptionError("--out " + out + " exists: give a new folder");
    if (std::sscanf(size.c_str(), "%dx%d", &o.image_size.width, &o.image_size.height) != 2)
      throw OptionError("--size '" + size + "': expected WIDTHxHEIGHT");
    o.empty = vm.count("empty") > 0;
    o.realistic_sensor = vm.count("realistic") > 0;
    const SyntheticTextures tex =
        load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data" / "faces");
    std::optional<HeadLibrary> heads;
    const std::shared_ptr<const HeadMesh> mesh = app::load_head_mesh_arg(mesh_args, vm);
    if (mesh && vm.count("ellipsoid-heads"))
      throw OptionError("--head-mesh and --ellipsoid-heads: give one of them");
    if (mesh)
      heads = single_head_library(mesh);  // every person wears it
    else if (!vm.count("ellipsoid-heads"))
      heads = load_head_library(fs::path(HEADLOC_SOURCE_DIR) / "data" / "heads");
    const HeadLibrary* lib = heads ? &*heads : nullptr;
    const SequenceRenderer r(o, tex, lib);
    Stopwatch watch;
    std::vector<double> ms;
    write_sequence(
        o, tex, out,
        [&](int i, int n) {
          ms.push_back(watch.elapsed_ms());
          watch = Stopwatch();
          if (i % 30 == 0 || i == n) std::fprintf(stderr, "\rrendered %d/%d frames", i, n);
          if (i == n) std::fprintf(stderr, "\n");
        },
        lib);
    std::fprintf(stderr,
                 "per frame (render + effects + truth + PNG write): median %.1f ms, max %.1f ms; "
                 "the cell's full ray cast (once): %.1f ms\n",
                 median(ms), summarize(ms).max, r.backdrop_ms());
    const cv::Vec3d& h = r.hazard_left();
    std::printf("wrote %d frames to %s\nhazard: [%.4f, %.4f, %.4f]\n", r.frames(), out.c_str(),
                h[0], h[1], h[2]);
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "monitor-make-sequence: error: " << e.what() << "\n";
    return 1;
  }
}
