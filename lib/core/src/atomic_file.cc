#include "headloc/core/atomic_file.h"

#include <unistd.h>

#include <fstream>
#include <system_error>

#include "headloc/core/error.h"

namespace headloc {

void write_file_atomic(const std::filesystem::path& path,
                       const std::function<void(const std::filesystem::path&)>& write) {
  namespace fs = std::filesystem;
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  if (!fs::is_directory(dir))
    throw FileError(path, "the folder " + dir.string() + " does not exist");
  // The temporary keeps the target's extension: OpenCV picks the writer by it.
  std::string tmp_name(1, '.');
  tmp_name += path.stem().string();
  tmp_name += ".tmp";
  tmp_name += std::to_string(::getpid());
  tmp_name += path.extension().string();
  const fs::path tmp = dir / tmp_name;
  try {
    write(tmp);
  } catch (...) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw;
  }
  std::error_code ec;
  if (!fs::exists(tmp, ec)) throw FileError(path, "nothing was written");
  fs::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw FileError(path, "cannot replace the file: " + ec.message());
  }
}

void write_text_atomic(const std::filesystem::path& path, const std::string& text) {
  write_file_atomic(path, [&](const std::filesystem::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    out << text;
    out.flush();
    if (!out) throw FileError(path, "write failed");
  });
}

}  // namespace headloc
