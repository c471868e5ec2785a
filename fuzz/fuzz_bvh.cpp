// libFuzzer target for the BVH parser and its forward kinematics (nodes/bvh.cpp).
#include "fuzz/fuzz_common.hpp"
#include "nodes/bvh.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gaitflow::fuzz::load_and_check_joints(data, size, &gaitflow::load_bvh_bytes, "fuzz.bvh", false);
}
