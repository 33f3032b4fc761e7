// Atomic file output: write to a temporary file beside the target, then rename over it, so a
// reader never sees a half-written rig, model or report, and a failure leaves the old file intact.
#pragma once

#include <filesystem>
#include <functional>
#include <string>

namespace headloc {

// Calls write(tmp_path) to produce the content at a temporary path in the target's folder, then
// renames it to path. Throws FileError (and removes the temporary) if write throws or the rename
// fails. The folder must exist.
void write_file_atomic(const std::filesystem::path& path,
                       const std::function<void(const std::filesystem::path& tmp_path)>& write);

// Writes text atomically.
void write_text_atomic(const std::filesystem::path& path, const std::string& text);

}  // namespace headloc
