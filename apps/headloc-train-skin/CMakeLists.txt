headloc_add_app(headloc-train-skin
  SOURCES main.cc
  DEPS headloc::core headloc::skin headloc::cli)
