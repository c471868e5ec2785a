// Regression tests for the bugs found while fuzzing the parsers and the store reader (issue 9;
// fuzz/, scripts/fuzz.sh). Each input is the minimised (or hand-reduced) input, embedded here.
// Under GAITFLOW_SANITIZE=ON these also run with ASan/UBSan/LSan, which is what caught some
// of them (a leak, signed overflow); in a plain build each test still checks the behaviour.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "fuzz/seed_store.hpp"
#include "nodes/asf_amc.hpp"
#include "nodes/body_model.hpp"
#include "nodes/bvh.hpp"
#include "nodes/c3d.hpp"
#include "pipelines/sweep.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
using Catch::Matchers::Contains;

namespace {

/// An ASF with the 13 bones the body model needs, all children of the root, no dofs (so an
/// AMC frame is a frame number and a root line). `units_length` is `:units length`.
std::string body_asf(const std::string& units_length = "0.45") {
  std::string s = ":version 1.10\n:name t\n:units\n  mass 1.0\n  length " + units_length +
                  "\n  angle deg\n:root\n  order TX TY TZ RX RY RZ\n  axis XYZ\n  position 0 0 0\n"
                  "  orientation 0 0 0\n:bonedata\n";
  const char* bones[] = {"lfemur",  "rfemur", "ltibia",   "lfoot",   "rtibia", "rfoot", "lhumerus",
                         "lradius", "lwrist", "rhumerus", "rradius", "rwrist", "head"};
  int id = 1;
  for (const char* b : bones)
    s += "  begin\n    id " + std::to_string(id++) + "\n    name " + b +
         "\n    direction 0 1 0\n    length 1\n    axis 0 0 0 XYZ\n  end\n";
  s += ":hierarchy\n  begin\n    root";
  for (const char* b : bones) s += std::string(" ") + b;
  return s + "\n  end\n";
}

/// A BVH with every joint load_bvh maps (a chain; the shape does not matter), 2 frames after
/// the T-pose; `root_x` is the root's Xposition in the frames, `hip_offset` LeftUpLeg's OFFSET x.
std::string chain_bvh(const std::string& root_x, const std::string& hip_offset) {
  const char* joints[] = {"LeftUpLeg",   "LeftLeg",  "LeftFoot", "RightUpLeg",   "RightLeg",  "RightFoot", "LeftArm",
                          "LeftForeArm", "LeftHand", "RightArm", "RightForeArm", "RightHand", "Head"};
  std::string s =
      "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
      "Zrotation Yrotation Xrotation\n";
  for (const char* j : joints)
    s += std::string(" JOINT ") + j + "\n {\n OFFSET " + (j == joints[0] ? hip_offset : "1") +
         " 0 0\n CHANNELS 3 Zrotation Yrotation Xrotation\n";
  s += " End Site\n {\n OFFSET 0 1 0\n }\n";
  for (std::size_t k = 0; k <= std::size(joints); ++k) s += " }\n";
  s += "MOTION\nFrames: 3\nFrame Time: .0083333\n";
  const std::size_t channels = 6 + 3 * std::size(joints);
  for (int f = 0; f < 3; ++f) {
    s += f == 0 ? "0" : root_x;
    for (std::size_t c = 1; c < channels; ++c) s += " 0";
    s += "\n";
  }
  return s;
}

}  // namespace

TEST_CASE("fuzz regression: an ASF bone named 'root' is refused, not walked forever", "[fuzz][asf]") {
  // Before: the hierarchy walk was keyed by name, so "root root" made the bone its own child:
  // an endless loop growing the bone list until memory ran out.
  const std::string asf = body_asf() +
                          ":bonedata\n  begin\n    name root\n    direction 0 1 0\n"
                          "    length 1\n  end\n:hierarchy\n  begin\n    root root\n  end\n";
  REQUIRE_THROWS_AS(parse_asf_text(asf, "rootbone.asf"), InputError);
  REQUIRE_THROWS_WITH(parse_asf_text(asf, "rootbone.asf"),
                      Contains("rootbone.asf:line") && Contains("reserved for the root"));
  // The minimal form of the same input.
  const std::string tiny = ":root\n:bonedata\nbegin\nname root\nend\n:hierarchy\nbegin\nroot root\nend\n";
  REQUIRE_THROWS_AS(parse_asf_text(tiny, "tiny.asf"), InputError);
}

TEST_CASE("fuzz regression: the ASF hierarchy walk still orders parents before children", "[fuzz][asf]") {
  // The index-keyed walk that replaced the name-keyed one: a chain declared child-first.
  const std::string asf = body_asf() +
                          ":bonedata\n  begin\n    name a\n    direction 0 1 0\n    length 1\n"
                          "  end\n  begin\n    name b\n    direction 1 0 0\n    length 2\n  end\n"
                          ":hierarchy\n  begin\n    a b\n    head a\n  end\n";
  const Skeleton s = parse_asf_text(asf, "chain.asf");
  REQUIRE(s.bones.size() == 15);
  const int a = s.find("a"), b = s.find("b"), head = s.find("head");
  REQUIRE(a > head);
  REQUIRE(b > a);
  REQUIRE(s.bones[static_cast<std::size_t>(b)].parent == a);
  REQUIRE(s.bones[static_cast<std::size_t>(a)].parent == head);
  REQUIRE(s.bones[static_cast<std::size_t>(head)].parent == -1);
}

TEST_CASE("fuzz regression: an ASF bone direction that overflows is an InputError", "[fuzz][asf]") {
  std::string asf = body_asf();
  asf.replace(asf.find("direction 0 1 0"), 15, "direction 1e308 1e308 0");
  REQUIRE_THROWS_WITH(parse_asf_text(asf, "dir.asf"), Contains("dir.asf:line") && Contains("too large"));
}

TEST_CASE("fuzz regression: AMC frame numbers at the int64 limit do not overflow", "[fuzz][amc]") {
  const Skeleton s = parse_asf_text(body_asf(), "body.asf");
  REQUIRE(load_amc_text("1\nroot 0 0 0 0 0 0\n2\nroot 0 0 0 0 0 0\n", s, "ok.amc").frames() == 2);
  // Before: expected_frame + 1 overflowed (UB; in practice LLONG_MIN was accepted as the
  // frame after LLONG_MAX).
  const std::string amc = "9223372036854775807\nroot 0 0 0 0 0 0\n-9223372036854775808\nroot 0 0 0 0 0 0\n";
  REQUIRE_THROWS_AS(load_amc_text(amc, s, "big.amc"), InputError);
  REQUIRE_THROWS_WITH(load_amc_text(amc, s, "big.amc"), Contains("big.amc:line 3") && Contains("follows frame"));
}

TEST_CASE("fuzz regression: AMC values whose positions overflow are an InputError naming the frame", "[fuzz][amc]") {
  // :units length 1e-300 scales to metres by 2.5e298: a root translation of 1e10 is inf.
  const Skeleton s = parse_asf_text(body_asf("1e-300"), "tiny-units.asf");
  const std::string amc = "1\nroot 0 0 0 0 0 0\n2\nroot 1e10 0 0 0 0 0\n";
  REQUIRE_THROWS_AS(load_amc_text(amc, s, "huge.amc"), InputError);
  REQUIRE_THROWS_WITH(load_amc_text(amc, s, "huge.amc"), Contains("huge.amc:frame 2") && Contains("non-finite"));
}

TEST_CASE("fuzz regression: BVH values whose positions overflow are an InputError naming the line", "[fuzz][bvh]") {
  const Joints ok = load_bvh_bytes(chain_bvh("1", "1"), "ok.bvh");
  REQUIRE(ok.frames() == 2);
  REQUIRE(ok.xyz.allFinite());
  // Before: 1e308 + 1e308 gave inf joints from a "successful" load.
  const std::string bvh = chain_bvh("1e308", "1e308");
  REQUIRE_THROWS_AS(load_bvh_bytes(bvh, "huge.bvh"), InputError);
  REQUIRE_THROWS_WITH(load_bvh_bytes(bvh, "huge.bvh"), Contains("huge.bvh:line") && Contains("non-finite"));
}

TEST_CASE("fuzz regression: an infinite C3D coordinate makes the marker invalid (NaN), never inf",
          "[fuzz][c3d][data]") {
  GAITFLOW_REQUIRE_DATA();
  std::string bytes = test::slurp(test::data_dir() + "/c3d/07/07_01.c3d");
  REQUIRE(bytes.size() > 512);
  auto u16 = [&](std::size_t at) {
    return static_cast<unsigned>(static_cast<unsigned char>(bytes[at])) |
           static_cast<unsigned>(static_cast<unsigned char>(bytes[at + 1])) << 8;
  };
  const unsigned points = u16(2), data_start = u16(16);
  float scale;
  std::memcpy(&scale, bytes.data() + 12, 4);
  REQUIRE(scale < 0);  // float data, 16 bytes a point, no analog samples
  REQUIRE(u16(4) == 0);
  // Frame 0: every point's x becomes +inf (its residual stays valid).
  const std::size_t frame0 = (data_start - 1) * 512;
  const float inf = std::numeric_limits<float>::infinity();
  for (unsigned p = 0; p < points; ++p) std::memcpy(bytes.data() + frame0 + 16 * p, &inf, 4);
  const Joints j = load_c3d_bytes(bytes, "inf.c3d");
  REQUIRE_FALSE(j.xyz.array().isInf().any());
  REQUIRE(j.at(0, joint::LKnee).array().isNaN().all());
  REQUIRE(j.at(0, joint::Pelvis).array().isNaN().all());
  REQUIRE(j.at(1, joint::LKnee).allFinite());
}

TEST_CASE("fuzz regression: a string dataset whose read fails part-way leaks nothing", "[fuzz][store]") {
  // fuzz_store found it: two corrupted bytes in a store make H5Dread fail after converting
  // two of the three variable-length strings; HDF5 1.10 had put them in its own conversion
  // buffer, so they were lost (a leak under LSan) until read_strings gave the read its own
  // vlen memory manager. The store is the fuzzer's seed, rebuilt here byte for byte.
  test::TempDir dir;
  const std::string path = dir / "seed.h5";
  fuzz::write_small_seed_store(path);
  REQUIRE(Store::open_read(path).read_strings("/trials/names") == std::vector<std::string>{"07_01", "07_02", ""});
  std::string bytes = test::slurp(path);
  // The fuzzer's change: byte 1931 0 -> 64, byte 6297 8 -> 63 (this HDF5 version's layout).
  if (bytes.size() != 9063 || bytes[1931] != 0 || bytes[6297] != 8) {
    WARN("store layout differs from the one the fuzzer saw (other HDF5 version): not run");
    return;
  }
  bytes[1931] = 64;
  bytes[6297] = 63;
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }
  // The store still opens; the string read fails with a StoreError (and, under LSan, the
  // strings converted before the failure are freed).
  const Store s = Store::open_read(path);
  REQUIRE_THROWS_AS(s.read_strings("/trials/names"), StoreError);
  REQUIRE_THROWS_WITH(s.read_strings("/trials/names"), Contains("/trials/names") && Contains("cannot read dataset"));
}

TEST_CASE("fuzz regression: grid ranges of up to 750,000 values are refused before they are expanded", "[fuzz][grid]") {
  // fuzz_grid's timeout inputs (> 1 s under ASan to expand and check each value): first a
  // 754,351-value range, then, once points were capped at 100,000, ranges of ~100,000 values.
  CHECK_THROWS_WITH(parse_grid("alpha=5:75440:.1"), Contains("too many values"));
  CHECK_THROWS_WITH(parse_grid("alpha=0:9938.:0.1"), Contains("too many values"));
  CHECK_THROWS_WITH(parse_grid("mu=-3:178088:02"), Contains("too many values"));
  CHECK_THROWS_WITH(parse_grid("alpha=0:9:1 mu=0:1.1:0.0001"), Contains("too many values"));
  CHECK_THROWS_WITH(parse_grid("alpha=0:999:1 mu=0:0.1:0.001"), Contains("101000 points; at most 100000"));
  const Grid axis = parse_grid("alpha=0:999.9:0.1");  // the largest axis allowed: 10,000 values
  CHECK(axis.points() == kMaxAxisValues);
  const Grid g = parse_grid("alpha=0:999.9:0.1 mu=0:0.09:0.01");  // and the largest grid
  CHECK(g.points() == kMaxGridPoints);
  CHECK(parse_grid(g.canonical()).points() == kMaxGridPoints);
}
