headloc_add_bench(calib_bench
  SOURCES calib_bench.cc
  DEPS headloc::calib headloc::core opencv_calib3d)
