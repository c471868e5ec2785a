// libFuzzer target for the C3D reader (nodes/c3d.cpp).
#include "fuzz/fuzz_common.hpp"
#include "nodes/c3d.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  gaitflow::fuzz::expect_only_gaitflow_errors(
      [&] {
        gaitflow::fuzz::check_joints(
            gaitflow::load_c3d_bytes(gaitflow::fuzz::as_text(data, size), "fuzz.c3d"), true);
      });
  return 0;
}
