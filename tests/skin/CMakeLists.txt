headloc_add_test(skin_test
  SOURCES skin_model_test.cc skin_classifier_test.cc skin_data_test.cc skin_training_test.cc
  DEPS headloc::skin headloc::core)
# Cross-validation over the 60 real photos: a few seconds in Release, too slow under ASan (it runs
# in the Release pass).
headloc_add_test(skin_quality_test
  SOURCES skin_quality_test.cc
  DEPS headloc::skin headloc::core
  LABELS no_asan)
# The programs end to end (messages, exit codes, outputs).
headloc_add_test(skin_cli_test
  SOURCES skin_cli_test.cc
  DEPS headloc::skin headloc::core)
add_dependencies(skin_cli_test headloc headloc-train-skin)
