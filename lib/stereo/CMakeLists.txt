headloc_add_library(stereo
  SOURCES src/rectifier.cc src/disparity.cc src/interest.cc src/interpolation.cc
          src/sad_reference.cc src/sad_scratch.cc src/sad_kernel_generic.cc
          src/sad_kernel_avx2.cc src/sad_kernel_avx512.cc src/triangulation.cc
          src/disparity_image.cc src/evaluation.cc src/speckle.cc src/stage_kernels.cc
          src/stage_kernels_avx2.cc
  DEPS headloc::core opencv_calib3d Eigen3::Eigen
  PRIVATE_DEPS Threads::Threads)
# Three variants of the SAD kernel, chosen at run time (sad_scratch.cc: select_sad_band).
set_source_files_properties(src/sad_kernel_avx2.cc PROPERTIES COMPILE_OPTIONS "-mavx2;-mbmi2")
set_source_files_properties(src/stage_kernels_avx2.cc PROPERTIES COMPILE_OPTIONS "-mavx2;-mpopcnt")
set_source_files_properties(src/sad_kernel_avx512.cc PROPERTIES COMPILE_OPTIONS
                            "-mavx2;-mbmi2;-mavx512f;-mavx512bw;-mavx512vl")
# Their own options (-mavx2, -O2) would not match the shared precompiled header (HEADLOC_PCH).
set_source_files_properties(src/sad_kernel_generic.cc src/sad_kernel_avx2.cc
                            src/sad_kernel_avx512.cc src/stage_kernels_avx2.cc
                            PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
if(CMAKE_BUILD_TYPE STREQUAL "Debug")
  # The kernels are unusably slow at -O0; keep them optimised (and checked) in Debug builds too.
  set_property(SOURCE src/sad_kernel_generic.cc src/sad_kernel_avx2.cc src/sad_kernel_avx512.cc
               src/stage_kernels.cc src/stage_kernels_avx2.cc
               APPEND PROPERTY COMPILE_OPTIONS "-O2")
endif()
