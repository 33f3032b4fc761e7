headloc_add_test(stereo_test
  SOURCES sad_matcher_test.cc disparity_test.cc triangulation_test.cc rectifier_test.cc
          evaluation_test.cc stage_kernels_test.cc
  DEPS headloc::stereo)
