find_package(JPEG REQUIRED)  # libjpeg(-turbo): the strict JPEG check of decode_image()
headloc_add_library(core
  SOURCES src/error.cc src/rig.cc src/pfm.cc src/image_io.cc src/atomic_file.cc src/stats.cc
          src/format.cc
  DEPS opencv_core opencv_imgproc opencv_imgcodecs Eigen3::Eigen
  PRIVATE_DEPS JPEG::JPEG)
