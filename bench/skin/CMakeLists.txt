headloc_add_bench(skin_bench SOURCES skin_bench.cc DEPS headloc::skin headloc::core opencv_imgproc)
# Skin recall and false positives across domains and light (renders of both workcell domains and
# the held-out photos; plain main).
add_executable(skin_domain_eval skin_domain_eval.cc)
target_link_libraries(skin_domain_eval PRIVATE headloc::skin headloc::testing headloc::core)
headloc_build_paths(skin_domain_eval)
headloc_common_flags(skin_domain_eval)
