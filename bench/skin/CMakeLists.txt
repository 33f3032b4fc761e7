headloc_add_bench(skin_bench SOURCES skin_bench.cc DEPS headloc::skin headloc::core opencv_imgproc)
