// Errors for bad user input (files, options, configs, cameras).
//
// Three tiers, as everywhere in headloc: a broken invariant is a bug and asserts; bad input from a
// user throws headloc::Error whose message names the input, the value and what was expected; an
// expected outcome (no head, no board, a timeout) is a value, never an exception.
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>

namespace headloc {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A file that cannot be read, written or parsed. The message always starts with the path.
class FileError : public Error {
 public:
  FileError(const std::filesystem::path& path, const std::string& what);
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// An option or configuration value out of its range: "<field> = <value>: <expected>".
class OptionError : public Error {
 public:
  using Error::Error;
};

// An output (log file, network output) that failed during the run; FAULT was published first.
class OutputError : public Error {
 public:
  using Error::Error;
};

// Throws OptionError("<field> = <value>: <expected>") unless ok.
void require_option(bool ok, const std::string& field, const std::string& value,
                    const std::string& expected);

}  // namespace headloc
