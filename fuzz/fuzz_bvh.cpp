// libFuzzer target for the BVH parser and its forward kinematics (nodes/bvh.cpp).
#include "fuzz/fuzz_common.hpp"
#include "nodes/bvh.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  gaitflow::fuzz::expect_only_gaitflow_errors(
      [&] {
        gaitflow::fuzz::check_joints(
            gaitflow::load_bvh_bytes(gaitflow::fuzz::as_text(data, size), "fuzz.bvh"), false);
      });
  return 0;
}
