#pragma once
// Error types of gaitflow. Every error that reaches the CLI maps to an exit code:
//   UsageError  -> 2 (bad command line or parameter, rejected before any work)
//   InputError  -> 2 (a malformed input file; the message names the file and the line/frame)
//   DataError   -> 3 (well-formed input that cannot be used: too few cycles, missing trial, ...)
//   StoreError  -> 4 (HDF5 store could not be read or written)
//   Interrupted -> 130 (a cancel flag was set: Ctrl-C or SIGTERM, as a shell reports SIGINT)
#include <stdexcept>
#include <string>

namespace gaitflow {

class Error : public std::runtime_error {
 public:
  Error(const std::string& what, int exit_code) : std::runtime_error(what), exit_code_(exit_code) {}
  int exit_code() const noexcept { return exit_code_; }

 private:
  int exit_code_;
};

class UsageError : public Error {
 public:
  explicit UsageError(const std::string& what) : Error(what, 2) {}
};

/// A malformed input file. `where` is e.g. "line 12", "frame 40", "byte 512".
class InputError : public Error {
 public:
  InputError(const std::string& file, const std::string& where, const std::string& what)
      : Error(file + (where.empty() ? "" : ":" + where) + ": " + what, 2), file_(file), where_(where) {}
  const std::string& file() const noexcept { return file_; }
  const std::string& where() const noexcept { return where_; }

 private:
  std::string file_, where_;
};

class DataError : public Error {
 public:
  explicit DataError(const std::string& what) : Error(what, 3) {}
};

class StoreError : public Error {
 public:
  explicit StoreError(const std::string& what) : Error(what, 4) {}
};

/// Thrown by work that checks a cancel flag once it is set (compute_identify, the sweep).
class Interrupted : public Error {
 public:
  Interrupted() : Error("interrupted", 130) {}
};

}  // namespace gaitflow
