headloc_add_bench(disparity_bench SOURCES disparity_bench.cc DEPS headloc::stereo opencv_calib3d)
