#pragma once
// Shared bits of the libFuzzer targets (see fuzz/CMakeLists.txt and scripts/fuzz.sh).
//
// Contract of every target: an input may make the parser throw gaitflow::Error (that is the
// expected outcome for malformed input and is swallowed); anything else -- another exception,
// a sanitizer report, a timeout, an abort -- is a bug and crashes the fuzzer.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <string_view>

#include "engine/errors.hpp"

namespace gaitflow::fuzz {

inline std::string_view as_text(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

/// The real CMU data: $GAITFLOW_DATA, else <source>/../shared/data/cmu ("" when absent).
inline std::string data_dir() {
  if (const char* e = std::getenv("GAITFLOW_DATA"); e && *e) return e;
  const std::filesystem::path p = std::filesystem::path(GAITFLOW_SOURCE_DIR) / ".." / "shared" / "data" / "cmu";
  std::error_code ec;
  if (std::filesystem::exists(p / "asfamc", ec)) return p.string();
  return "";
}

inline std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

/// Runs `f`; a gaitflow::Error is the expected outcome for bad input, anything else escapes.
template <class F>
void expect_only_gaitflow_errors(F&& f) {
  try {
    f();
  } catch (const gaitflow::Error& e) {
    // malformed input rejected with a proper error: fine
    if (std::getenv("GAITFLOW_FUZZ_VERBOSE")) std::fprintf(stderr, "rejected: %s\n", e.what());
  }
}

/// Numeric guard on a successful load: joints are finite, or NaN where `nan_ok` (C3D's
/// invalid markers); never inf. A violation aborts (it is a bug, like a crash).
template <class J>
void check_joints(const J& j, bool nan_ok) {
  const bool bad = nan_ok ? j.xyz.array().isInf().any() : !j.xyz.allFinite();
  if (bad) {
    std::fprintf(stderr, "fuzz: a successful load returned %s joint coordinates\n", nan_ok ? "infinite" : "non-finite");
    std::abort();
  }
}

/// The whole of a joints-parser target: `load(bytes, name)` on the input, then check_joints.
/// Returns 0 (libFuzzer's "keep going").
template <class Load>
int load_and_check_joints(const std::uint8_t* data, std::size_t size, Load load, const char* name, bool nan_ok) {
  expect_only_gaitflow_errors([&] { check_joints(load(as_text(data, size), name), nan_ok); });
  return 0;
}

}  // namespace gaitflow::fuzz
