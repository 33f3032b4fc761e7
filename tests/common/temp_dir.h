// A test program's temporary folders: <temp>/<name>_<pid>, made empty, and removed when the
// program ends normally (so a test run leaves nothing in the system's temporary directory). Set
// HEADLOC_KEEP_TEST_FILES=1 to keep them for a look. Only the process that made a folder removes
// it: a forked child (a death test, a server started by fork) exits without touching it.
#pragma once

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

namespace headloc::test {

class TempDirRegistry {
 public:
  TempDirRegistry(const TempDirRegistry&) = delete;
  TempDirRegistry& operator=(const TempDirRegistry&) = delete;

  static TempDirRegistry& instance() {
    static TempDirRegistry registry;
    return registry;
  }

  void add(std::filesystem::path dir) {
    const std::lock_guard<std::mutex> lock(mutex_);
    dirs_.push_back(std::move(dir));
  }

  ~TempDirRegistry() {
    if (::getpid() != owner_ || std::getenv("HEADLOC_KEEP_TEST_FILES") != nullptr) return;
    for (const std::filesystem::path& dir : dirs_) {
      std::error_code ignored;  // nothing left to report to at exit
      std::filesystem::remove_all(dir, ignored);
    }
  }

 private:
  TempDirRegistry() = default;

  pid_t owner_ = ::getpid();
  std::mutex mutex_;
  std::vector<std::filesystem::path> dirs_;
};

// <temp>/<name>_<pid>, empty (removed first if it was there), removed at the program's end.
inline std::filesystem::path process_temp_dir(const std::string& name) {
  const std::filesystem::path p =
      std::filesystem::temp_directory_path() / (name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  TempDirRegistry::instance().add(p);
  return p;
}

}  // namespace headloc::test
