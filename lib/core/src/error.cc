#include "headloc/core/error.h"

namespace headloc {

FileError::FileError(const std::filesystem::path& path, const std::string& what)
    : Error(path.string() + ": " + what), path_(path) {}

void require_option(bool ok, const std::string& field, const std::string& value,
                    const std::string& expected) {
  if (!ok) throw OptionError(field + " = " + value + ": expected " + expected);
}

}  // namespace headloc
