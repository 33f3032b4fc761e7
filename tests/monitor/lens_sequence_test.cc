// End to end on the rendered family lens_covered (lib/testing sequence_families.h): the monitor's
// step (faults, state machine) on its frames goes to FAULT with lens_obstructed from the first
// covered frame, and not before. Four frames are rendered (about 0.2 s each).
#include <gtest/gtest.h>

#include <filesystem>

#include "headloc/monitor/monitor.h"
#include "headloc/testing/sequence_families.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

TEST(LensSequence, TheMonitorFaultsWithLensObstructedFromTheFirstCoveredFrame) {
  const SyntheticTextures textures =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
  SequenceOptions o;
  o.family = "lens_covered";
  o.seed = 1;
  o.seconds = 1;
  const SequenceRenderer r(o, textures);
  const int onset = r.frames() / 3;  // the family covers the lens from a third of the way
  MonitorConfig config;
  config.hazard_left = r.hazard_left();
  config.zones = {{"danger", ZoneKind::kStop, 1.0}};
  config.faults.max_processing_ms = 10000;
  config.faults.frozen_frames = 0;
  config.faults.rig_check.enabled = false;  // not what this test is about (and slow)
  config.state_machine.restart_interlock = false;
  config.state_machine.hold_time_s = 0;
  Monitor monitor(config, r.rig(), std::nullopt);
  std::int64_t now_ns = 1'000'000'000;
  for (int i : {onset - 3, onset - 1, onset, onset + 1}) {
    const SequenceFrame f = r.render(i);
    StereoFrame frame;
    frame.name = std::to_string(i);
    frame.left = f.left;
    frame.right = f.right;
    frame.t_left_ns = frame.t_right_ns = now_ns;
    const PerceptionResult p;  // no heads, no disparity: the image checks are under test
    const MonitorStep step = monitor.step(frame, &p, "", now_ns, i / 30.0);
    now_ns += 33'333'333;
    const bool obstructed =
        fault_bits(step.faults) & static_cast<std::uint32_t>(FaultCode::kLensObstructed);
    EXPECT_EQ(f.fault, i >= onset);
    EXPECT_EQ(obstructed, f.fault) << "frame " << i;
    if (f.fault) {
      EXPECT_EQ(step.state, SafetyState::kFault) << "frame " << i;
    }
  }
}

}  // namespace
}  // namespace headloc
