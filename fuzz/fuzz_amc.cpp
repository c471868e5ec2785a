// libFuzzer target for the Acclaim parsers (nodes/asf_amc.cpp).
//
// Built twice (fuzz/CMakeLists.txt):
//  * fuzz_amc: the input is AMC text, parsed against a fixed real skeleton loaded once
//    ($GAITFLOW_FUZZ_ASF, else <data>/asfamc/07/07.asf), then forward kinematics;
//  * fuzz_asf (GAITFLOW_FUZZ_ASF_MODE): the input is ASF text; a skeleton that parses is then
//    driven through load_amc_text() with a 2-frame AMC generated for it (values taken from the
//    input's bytes), so forward kinematics runs on every skeleton the parser accepts.
#include <cstdio>
#include <cstdlib>
#include <string>

#include "fuzz/fuzz_common.hpp"
#include "nodes/asf_amc.hpp"
#include "nodes/detail/text_lines.hpp"

using namespace gaitflow;

#ifndef GAITFLOW_FUZZ_ASF_MODE

namespace {
const Skeleton& skeleton() {
  static const Skeleton skel = [] {
    std::string path;
    if (const char* e = std::getenv("GAITFLOW_FUZZ_ASF"); e && *e) path = e;
    else if (const std::string d = fuzz::data_dir(); !d.empty()) path = d + "/asfamc/07/07.asf";
    if (path.empty()) {
      std::fprintf(stderr, "fuzz_amc: no skeleton: set GAITFLOW_FUZZ_ASF or GAITFLOW_DATA\n");
      std::abort();
    }
    return parse_asf(path);  // a throw here (bad skeleton) aborts: that is a set-up error
  }();
  return skel;
}
}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  (void)skeleton();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::expect_only_gaitflow_errors(
      [&] { fuzz::check_joints(load_amc_text(fuzz::as_text(data, size), skeleton(), "fuzz.amc"), false); });
  return 0;
}

#else  // ASF mode

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::expect_only_gaitflow_errors([&] {
    const Skeleton skel = parse_asf_text(fuzz::as_text(data, size), "fuzz.asf");
    // A 2-frame AMC that fits this skeleton, its values drawn from the input bytes.
    std::size_t k = 0;
    auto value = [&] {
      const int b = size ? static_cast<int>(data[k++ % size]) : 0;
      return std::to_string(b - 128) + "." + std::to_string(b % 10);
    };
    std::string amc = ":FULLY-SPECIFIED\n:DEGREES\n";
    for (int f = 1; f <= 2; ++f) {
      amc += std::to_string(f) + "\nroot";
      for (std::size_t c = 0; c < skel.root_order.size(); ++c) amc += " " + value();
      amc += "\n";
      for (const AsfBone& b : skel.bones) {
        // Names the AMC grammar cannot carry (comments, keywords, frame numbers) are left
        // out; the parser then reports the bone as missing, which is fine.
        long long n;
        if (b.dof.empty() || b.name[0] == '#' || b.name[0] == ':' || b.name == "root" ||
            gaitflow::text::parse_int(b.name, n))
          continue;
        amc += b.name;
        for (std::size_t c = 0; c < b.dof.size(); ++c) amc += " " + value();
        amc += "\n";
      }
    }
    fuzz::check_joints(load_amc_text(amc, skel, "fuzz-generated.amc"), false);
  });
  return 0;
}

#endif
