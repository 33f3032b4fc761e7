headloc_add_test(skin_test
  SOURCES skin_model_test.cc skin_classifier_test.cc
  DEPS headloc::skin headloc::core)
