headloc_add_test(
    io_test SOURCES io_test.cc DEPS headloc::io headloc::core opencv_imgcodecs opencv_imgproc)
