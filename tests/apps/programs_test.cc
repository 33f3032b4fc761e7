// Every program, bench and tool as a user first meets it: --version, --help with the exit-status
// table of docs/architecture.md, and an unknown option refused with exit status 1. Plus the
// exception-to-exit-status mapping of apps/common/cli.h.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "common/cli.h"
#include "headloc/core/version.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

struct Result {
  int status;
  std::string output;  // stdout and stderr
};

Result run(const std::string& command) {
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return {-1, "popen failed"};
  std::string out;
  std::array<char, 4096> buf{};
  std::size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0) out.append(buf.data(), n);
  const int status = pclose(pipe);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

struct Tool {
  std::string name;     // as --version names it
  std::string command;  // the binary, and the sub-command for headloc's
  bool built_always;    // false: a bench tool, built only with HEADLOC_BUILD_BENCH
};

std::vector<Tool> tools() {
  const std::string bin = std::string(HEADLOC_BINARY_DIR) + "/bin/";
  std::vector<Tool> t = {{"headloc", bin + "headloc", true},
                         {"headloc-calibrate", bin + "headloc-calibrate", true},
                         {"headloc-train-skin", bin + "headloc-train-skin", true},
                         {"headloc-monitor", bin + "headloc-monitor", true},
                         {"monitor-soak", bin + "monitor-soak", false},
                         {"mqtt-fanin", bin + "mqtt-fanin", false}};
  for (const char* c : {"rectify", "disparity", "eval-disparity", "skin", "locate"})
    t.push_back({std::string("headloc ") + c, bin + "headloc " + c, true});
  return t;
}

bool present(const Tool& t) { return fs::exists(t.command.substr(0, t.command.find(' '))); }

// The codes of docs/architecture.md's "Exit status" table that apply to `program`.
std::set<int> documented_codes(const std::string& program) {
  std::ifstream in(fs::path(HEADLOC_SOURCE_DIR) / "docs/architecture.md");
  std::set<int> codes;
  bool in_section = false;
  const std::regex row(R"(^\| (\d+) \| [^|]+ \| ([^|]+) \|$)");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("## ", 0) == 0) in_section = line == "## Exit status";
    std::smatch m;
    if (!in_section || !std::regex_match(line, m, row)) continue;
    // "all", or the programs in backticks (a sub-command counts as its program).
    const std::string who = m[2];
    const std::string base = program.substr(0, program.find(' '));
    const bool applies =
        who.rfind("all", 0) == 0 || who.find("`" + base + "`") != std::string::npos;
    if (applies) codes.insert(std::stoi(m[1]));
  }
  return codes;
}

// The codes an "exit status: 0 ok; 1 ...; 4 ..." line lists.
std::set<int> help_codes(const std::string& help) {
  std::set<int> codes;
  const auto at = help.find("exit status:");
  if (at == std::string::npos) return codes;
  const std::string line = help.substr(at, help.find('\n', at) - at);
  const std::regex code(R"((?:: |; )(\d+) )");
  for (std::sregex_iterator it(line.begin(), line.end(), code), end; it != end; ++it)
    codes.insert(std::stoi((*it)[1]));
  return codes;
}

TEST(Programs, VersionIsTheProjectVersion) {
  EXPECT_TRUE(std::regex_match(std::string(kVersion), std::regex(R"(\d+\.\d+\.\d+)"))) << kVersion;
  int checked = 0;
  for (const Tool& t : tools()) {
    if (!present(t)) {
      EXPECT_FALSE(t.built_always) << t.command << " was not built";
      continue;
    }
    const Result r = run(t.command + " --version");
    EXPECT_EQ(r.status, 0) << t.command << "\n" << r.output;
    EXPECT_EQ(r.output.substr(0, r.output.find('\n')), t.name + " " + kVersion) << r.output;
    ++checked;
  }
  EXPECT_GE(checked, 9);
}

TEST(Programs, HelpPrintsTheDocumentedExitStatuses) {
  EXPECT_EQ(documented_codes("headloc-monitor"), (std::set<int>{0, 1, 2, 3, 4}));
  EXPECT_EQ(documented_codes("headloc locate"), (std::set<int>{0, 1, 4}));
  for (const Tool& t : tools()) {
    if (!present(t)) continue;
    const Result r = run(t.command + " --help");
    EXPECT_EQ(r.status, 0) << t.command << "\n" << r.output;
    EXPECT_NE(r.output.find("usage: "), std::string::npos) << t.command << "\n" << r.output;
    EXPECT_EQ(help_codes(r.output), documented_codes(t.name)) << t.command << "\n" << r.output;
  }
}

TEST(Programs, AnUnknownOptionIsRefusedWithStatusOne) {
  for (const Tool& t : tools()) {
    if (!present(t)) continue;
    const Result r = run(t.command + " --no-such-option 1");
    EXPECT_EQ(r.status, app::kExitBadInput) << t.command << "\n" << r.output;
    EXPECT_NE(r.output.find("unrecognised option '--no-such-option'"), std::string::npos)
        << t.command << "\n"
        << r.output;
  }
  const Result unknown = run(std::string(HEADLOC_BINARY_DIR) + "/bin/headloc frobnicate");
  EXPECT_EQ(unknown.status, app::kExitBadInput);
  EXPECT_NE(unknown.output.find("unknown command 'frobnicate'"), std::string::npos);
}

TEST(Programs, RunMainMapsEveryExceptionToAnExitStatus) {
  testing::internal::CaptureStderr();
  EXPECT_EQ(app::run_main("p", [] { return 7; }), 7);
  EXPECT_EQ(app::run_main("p", []() -> int { throw OptionError("--x = 1: expected 2"); }),
            app::kExitBadInput);
  EXPECT_EQ(app::run_main("p",
                          []() -> int {
                            throw fs::filesystem_error("loop", "/a",
                                                       std::make_error_code(std::errc::io_error));
                          }),
            app::kExitBadInput);
  EXPECT_EQ(app::run_main("p", []() -> int { throw std::runtime_error("boom"); }), app::kExitError);
  EXPECT_EQ(app::run_main("p", []() -> int { throw 42; }), app::kExitError);
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("p: error: --x = 1: expected 2"), std::string::npos) << err;
  EXPECT_NE(err.find("p: unexpected error: boom"), std::string::npos) << err;
  EXPECT_NE(err.find("not a std::exception"), std::string::npos) << err;
}

// headloc-monitor's mapping (apps/headloc-monitor/main.cc): a run failure keeps its own status,
// anything before the run, std::exception or not, is "nothing ran".
struct FakeRunFailure : std::runtime_error {
  FakeRunFailure() : std::runtime_error("disk full") {}
  int exit_status() const { return 3; }
};

TEST(Programs, RunMainWithFailureCatchesEveryException) {
  constexpr int kBefore = 1;
  testing::internal::CaptureStderr();
  EXPECT_EQ(app::run_main_with_failure<FakeRunFailure>("m", kBefore, "FAULT was published",
                                                       [] { return 2; }),
            2);
  EXPECT_EQ(app::run_main_with_failure<FakeRunFailure>("m", kBefore, "FAULT was published",
                                                       []() -> int { throw FakeRunFailure(); }),
            3);
  EXPECT_EQ(
      app::run_main_with_failure<FakeRunFailure>(
          "m", kBefore, "FAULT was published",
          []() -> int { throw fs::filesystem_error("loop", "/r/frames", std::error_code()); }),
      kBefore);
  EXPECT_EQ(app::run_main_with_failure<FakeRunFailure>("m", kBefore, "FAULT was published",
                                                       []() -> int { throw 42; }),
            kBefore);
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("m: error during the run (FAULT was published): disk full"), std::string::npos)
      << err;
  EXPECT_NE(err.find("m: error: filesystem error: loop"), std::string::npos) << err;
  EXPECT_NE(err.find("m: error: an exception that is not a std::exception"), std::string::npos)
      << err;
}

}  // namespace
}  // namespace headloc
