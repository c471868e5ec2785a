// libFuzzer target for the C3D reader (nodes/c3d.cpp); invalid markers load as NaN.
#include "fuzz/fuzz_common.hpp"
#include "nodes/c3d.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gaitflow::fuzz::load_and_check_joints(data, size, &gaitflow::load_c3d_bytes, "fuzz.c3d", true);
}
