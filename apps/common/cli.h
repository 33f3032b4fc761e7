// Shared command-line helpers for the programs (Boost.Program_options).
#pragma once

#include <iostream>
#include <sstream>
#include <string>

#include <boost/program_options.hpp>

#include "headloc/core/error.h"

namespace headloc::app {

namespace po = boost::program_options;

// Parses argv against desc. Returns false (after printing usage to stdout) when --help was given.
// Throws OptionError with Boost's message on unknown or malformed options, naming the program.
inline bool parse_command_line(int argc, char** argv, const po::options_description& desc,
                               po::variables_map& vm, const std::string& usage_line) {
  try {
    po::store(po::command_line_parser(argc, argv).options(desc).run(), vm);
    if (vm.count("help")) {
      std::cout << "usage: " << usage_line << "\n\n" << desc << "\n";
      return false;
    }
    po::notify(vm);
  } catch (const po::error& e) {
    throw OptionError(std::string(e.what()) + " (see --help)");
  }
  return true;
}

// A double option whose default --help shows as people write it ("0.4", not
// "0.40000000000000002"): 6 significant digits.
inline po::typed_value<double>* value_with_default(double* v) {
  std::ostringstream text;
  text << *v;
  return po::value(v)->default_value(*v, text.str());
}

}  // namespace headloc::app
