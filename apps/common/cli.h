// The one command-line helper of every headloc program, bench and tool (Boost.Program_options):
// --help (usage, options and the exit-status table) and --version everywhere, unknown or
// malformed options an error, and one mapping from exceptions to exit statuses.
// CMake target: headloc::cli (header-only; apps/common/CMakeLists.txt).
#pragma once

#include <exception>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <boost/program_options.hpp>

#include "headloc/core/error.h"
#include "headloc/core/version.h"

namespace headloc::app {

namespace po = boost::program_options;

// Exit statuses (docs/architecture.md, "Exit status"). Every program uses 0, 1 and 4 with these
// meanings; headloc-monitor adds 2 and 3 (apps/headloc-monitor/monitor_app.h).
inline constexpr int kExitSuccess = 0;
inline constexpr int kExitBadInput = 1;  // bad option, input file or config: nothing was done
inline constexpr int kExitError = 4;     // any other error (an unexpected exception)

struct ExitStatus {
  int code;
  std::string meaning;
};
// The table of the offline programs, benches and tools.
inline std::vector<ExitStatus> standard_exit_statuses() {
  return {{kExitSuccess, "ok"},
          {kExitBadInput, "bad option, input file or config (the message names it)"},
          {kExitError, "any other error"}};
}
// "exit status: 0 ok; 1 ...; 4 ..." as --help prints it.
inline std::string exit_status_text(const std::vector<ExitStatus>& statuses) {
  std::string text = "exit status:";
  for (std::size_t i = 0; i < statuses.size(); ++i)
    text += (i ? "; " : " ") + std::to_string(statuses[i].code) + " " + statuses[i].meaning;
  return text;
}

// "headloc-monitor 0.1.0" (and the git describe of the configured tree on a second line).
inline std::string version_text(const std::string& program) {
  std::string text = program + " " + kVersion + "\n";
  if (kGitDescribe[0] != '\0') text += std::string("git ") + kGitDescribe + "\n";
  return text;
}

struct Program {
  std::string name;   // as the messages name it: "headloc-monitor", "headloc locate"
  std::string usage;  // the usage line(s), after "usage: "
  std::vector<ExitStatus> exit_statuses = standard_exit_statuses();
  po::positional_options_description positional;  // none by default
};

// Parses argv against desc, to which it adds --help/-h and --version. Returns false after
// printing usage, options and exit statuses (--help) or the version (--version) to stdout: the
// program then exits 0. Throws OptionError with Boost's message (which names the option) for an
// unknown option, a missing or malformed value, or a missing required option.
inline bool parse_command_line(int argc, char** argv, po::options_description& desc,
                               po::variables_map& vm, const Program& program) {
  if (!desc.find_nothrow("help", false)) desc.add_options()("help,h", "print this help and exit");
  desc.add_options()("version", "print the version and exit");
  try {
    po::store(
        po::command_line_parser(argc, argv).options(desc).positional(program.positional).run(), vm);
    if (vm.count("help")) {
      std::cout << "usage: " << program.usage << "\n\n"
                << desc << "\n"
                << exit_status_text(program.exit_statuses) << "\n";
      return false;
    }
    if (vm.count("version")) {
      std::cout << version_text(program.name);
      return false;
    }
    po::notify(vm);
  } catch (const po::error& e) {
    throw OptionError(std::string(e.what()) + " (see --help)");
  }
  return true;
}

// The same for a program named by its usage line's leading words ("headloc disparity --left L"
// names "headloc disparity"), with the standard exit statuses.
inline bool parse_command_line(int argc, char** argv, po::options_description& desc,
                               po::variables_map& vm, const std::string& usage_line) {
  Program program;
  program.usage = usage_line;
  std::istringstream words(usage_line);
  for (std::string w; words >> w && w[0] != '-' && w[0] != '[' && w[0] != '(';)
    program.name += (program.name.empty() ? "" : " ") + w;
  return parse_command_line(argc, argv, desc, vm, program);
}

// Runs body() and maps what escapes it to the standard exit statuses, with one message on stderr:
// "<program>: error: <message>" (headloc::Error or a filesystem error: 1) or "<program>: unexpected
// error: ..." (4).
template <typename Body>
int run_main(const std::string& program, Body&& body) {
  try {
    return std::forward<Body>(body)();
  } catch (const Error& e) {
    std::cerr << program << ": error: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const std::filesystem::filesystem_error& e) {
    // An input path that cannot be walked (a symlink loop, no permission): it names the path.
    std::cerr << program << ": error: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::cerr << program << ": unexpected error: " << e.what() << "\n";
    return kExitError;
  } catch (...) {
    std::cerr << program << ": unexpected error: an exception that is not a std::exception\n";
    return kExitError;
  }
}

// For a program whose run ends with statuses of its own (headloc-monitor): a Failure (an exception
// type with exit_status()) ended a run that had started: "<program>: error during the run
// (<note>): ..." and its status. Anything else, std::exception or not, happened before the run:
// "<program>: error: ..." and `before` (nothing ran).
template <typename Failure, typename Body>
int run_main_with_failure(const std::string& program, int before, const std::string& note,
                          Body&& body) {
  try {
    return std::forward<Body>(body)();
  } catch (const Failure& e) {
    std::cerr << program << ": error during the run (" << note << "): " << e.what() << "\n";
    return e.exit_status();
  } catch (const std::exception& e) {
    std::cerr << program << ": error: " << e.what() << "\n";
    return before;
  } catch (...) {
    std::cerr << program << ": error: an exception that is not a std::exception\n";
    return before;
  }
}

// A double option whose default --help shows as people write it ("0.4", not
// "0.40000000000000002"): 6 significant digits.
inline po::typed_value<double>* value_with_default(double* v) {
  std::ostringstream text;
  text << *v;
  return po::value(v)->default_value(*v, text.str());
}

}  // namespace headloc::app
