// The ingest pipeline end to end through the CLI: store contract read back through the plain
// HDF5 C API, determinism across thread counts, and broken inputs leaving a store untouched.
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <set>

#include "engine/config.hpp"
#include "engine/store.hpp"
#include "nodes/asf_amc.hpp"
#include "nodes/cycles.hpp"
#include "nodes/postures.hpp"
#include "nodes/detail/text_lines.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;
using test::slurp;

namespace {

void spit(const std::string& path, const std::string& bytes) {
  fs::create_directories(fs::path(path).parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

/// Reads a whole dataset of doubles with the plain C API; returns its dims too.
std::vector<double> h5_read_f64(hid_t f, const char* name, std::vector<hsize_t>& dims) {
  hid_t d = H5Dopen2(f, name, H5P_DEFAULT);
  REQUIRE(d >= 0);
  hid_t s = H5Dget_space(d);
  const int rank = H5Sget_simple_extent_ndims(s);
  dims.assign(static_cast<std::size_t>(rank), 0);
  H5Sget_simple_extent_dims(s, dims.data(), nullptr);
  hssize_t n = H5Sget_simple_extent_npoints(s);
  std::vector<double> v(static_cast<std::size_t>(n));
  REQUIRE(H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) >= 0);
  H5Sclose(s);
  H5Dclose(d);
  return v;
}
std::vector<long long> h5_read_i64(hid_t f, const char* name) {
  hid_t d = H5Dopen2(f, name, H5P_DEFAULT);
  REQUIRE(d >= 0);
  hid_t s = H5Dget_space(d);
  std::vector<long long> v(static_cast<std::size_t>(H5Sget_simple_extent_npoints(s)));
  REQUIRE(H5Dread(d, H5T_NATIVE_LLONG, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) >= 0);
  H5Sclose(s);
  H5Dclose(d);
  return v;
}

bool has_temp_files(const fs::path& dir) {
  for (auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string().find(".tmp.") != std::string::npos) return true;
  return false;
}

/// The error tests' set-up: a store of 02_01 in a temp dir (and its bytes, which a failing
/// ingest must leave unchanged) and fake data directories beside the real data. Without the
/// data it does nothing (the test then skips).
struct IngestedStore {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  const fs::path real{test::data_dir()};
  std::string before;
  IngestedStore() {
    if (test::data_dir().empty()) return;
    REQUIRE(test::ingest(store, "02_01") == 0);
    before = slurp(store);
  }
  /// Fills `data` with the real asfamc/07/07.asf and `bytes` as `file`.
  void fake_data(const test::TempDir& data, const std::string& file, const std::string& bytes) const {
    fs::create_directories(data.path / "asfamc/07");
    fs::copy_file(real / "asfamc/07/07.asf", data.path / "asfamc/07/07.asf");
    spit(data / file, bytes);
  }
};

}  // namespace

TEST_CASE("Ingest writes the store contract, read back through the plain HDF5 C API", "[ingest][store][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  REQUIRE(test::ingest(store, "02_01,07_01,35_01", " --threads 2") == 0);
  // The reference: the same trial loaded directly.
  const TrialSpec spec = locate_trial("07_01", test::data_dir(), Format::Amc);
  const Joints j = load_amc(spec.path, parse_asf(spec.skeleton));
  const CycleDetection det = detect_cycles(j);
  REQUIRE(!det.kept.empty());

  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  hid_t f = H5Fopen(store.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  REQUIRE(f >= 0);
  std::vector<hsize_t> dims;
  const auto joints = h5_read_f64(f, "/trials/07_01/joints", dims);
  REQUIRE(dims == std::vector<hsize_t>{316, 15, 3});
  for (int t : {0, 100, 315})
    for (int k : {0, 4, 14})
      for (int c = 0; c < 3; ++c) CHECK(joints[(t * 15 + k) * 3 + c] == j.at(t, k)[c]);

  const auto starts = h5_read_i64(f, "/cycles/start");
  const auto stops = h5_read_i64(f, "/cycles/stop");
  const auto offsets = h5_read_i64(f, "/postures/offsets");
  REQUIRE(offsets.size() == starts.size() + 1);
  REQUIRE(offsets.front() == 0);
  for (std::size_t i = 0; i < starts.size(); ++i) CHECK(offsets[i + 1] - offsets[i] == stops[i] - starts[i]);
  const auto postures = h5_read_f64(f, "/postures/data", dims);
  REQUIRE(dims.size() == 2);
  CHECK(dims[1] == 36);
  CHECK(static_cast<long long>(dims[0]) == offsets.back());
  // Trials are written in list order: 02_01's cycles, then 07_01's. Find 07_01's first cycle.
  std::size_t idx = 0;
  while (idx < starts.size() && starts[idx] != det.kept[0].start) ++idx;
  REQUIRE(idx < starts.size());
  REQUIRE(stops[idx] == det.kept[0].stop);
  Eigen::Matrix3d axes;
  REQUIRE(heading_frame(j, static_cast<int>(det.kept[0].start), static_cast<int>(det.kept[0].stop), axes));
  const RowMatrix ref =
      compute_postures(j, static_cast<int>(det.kept[0].start), static_cast<int>(det.kept[0].stop), axes);
  for (long long r = 0; r < stops[idx] - starts[idx]; r += 7)
    for (int c = 0; c < 36; ++c)
      CHECK(postures[static_cast<std::size_t>((offsets[idx] + r) * 36 + c)] == Approx(ref(r, c)).margin(1e-15));
  const auto closing = h5_read_f64(f, "/postures/closing", dims);
  REQUIRE(dims == std::vector<hsize_t>{starts.size(), 36});
  for (int c = 0; c < 36; ++c) CHECK(closing[idx * 36 + c] == Approx(ref(ref.rows() - 1, c)).margin(1e-15));
  H5Fclose(f);
}

TEST_CASE("Ingest stores the leg-angle signal, its left-behind maxima are exactly the cycle boundaries",
          "[ingest][cycles][store][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  REQUIRE(test::ingest(store, "02_01,07_01,35_01,35_14", " --threads 2") == 0);
  const Store st = Store::open_read(store);
  const auto c_trial = st.read_strings("/cycles/trial");
  const auto c_start = st.read_i64("/cycles/start").data, c_stop = st.read_i64("/cycles/stop").data;
  const auto d_trial = st.read_strings("/cycles/discarded/trial");
  const auto d_start = st.read_i64("/cycles/discarded/start").data, d_stop = st.read_i64("/cycles/discarded/stop").data;
  std::size_t boundaries = 0;
  for (const std::string& t : st.list("/trials")) {
    INFO("trial " << t);
    const std::string g = "/trials/" + t;
    const auto angle = st.read_f64(g + "/leg_angle").data;
    const auto maxima = st.read_i64(g + "/maxima").data;
    const auto kind = st.read_strings(g + "/maxima_kind");
    const auto T = static_cast<std::int64_t>(angle.size());
    REQUIRE(st.shape(g + "/joints").front() == static_cast<hsize_t>(T));
    REQUIRE(kind.size() == maxima.size());
    // Each candidate is a local maximum of the stored signal, in frame order.
    std::set<std::int64_t> left;
    for (std::size_t i = 0; i < maxima.size(); ++i) {
      const std::int64_t m = maxima[i];
      REQUIRE(m > 0);
      REQUIRE(m + 1 < T);
      if (i) CHECK(maxima[i - 1] < m);
      CHECK(angle[m] > angle[m - 1]);
      CHECK(angle[m] >= angle[m + 1]);
      CHECK((kind[i] == "left behind" || kind[i] == "right behind" || kind[i] == "too low" ||
             kind[i] == "neither leg behind"));
      if (kind[i] == "left behind") left.insert(m);
    }
    // The kept and discarded cycles of the trial tile [0, T) and their boundaries, the trial's
    // ends aside, are exactly the left-behind maxima.
    std::vector<std::pair<std::int64_t, std::int64_t>> spans;
    for (std::size_t i = 0; i < c_trial.size(); ++i)
      if (c_trial[i] == t) spans.emplace_back(c_start[i], c_stop[i]);
    const std::size_t kept = spans.size();
    for (std::size_t i = 0; i < d_trial.size(); ++i)
      if (d_trial[i] == t) spans.emplace_back(d_start[i], d_stop[i]);
    std::sort(spans.begin(), spans.end());
    REQUIRE(!spans.empty());
    CHECK(spans.front().first == 0);
    CHECK(spans.back().second == T);
    for (std::size_t i = 0; i + 1 < spans.size(); ++i) CHECK(spans[i].second == spans[i + 1].first);
    std::set<std::int64_t> ends;
    for (const auto& [a, b] : spans) ends.insert({a, b});
    std::set<std::int64_t> expected = left;
    expected.insert({0, T});
    CHECK(ends == expected);
    for (std::size_t i = 0; i < c_trial.size(); ++i)
      if (c_trial[i] == t) {
        CHECK(left.count(c_start[i]) == 1);
        CHECK(left.count(c_stop[i]) == 1);
      }
    boundaries += left.size();
    CHECK(kept > 0);
  }
  CHECK(boundaries >= 8);
  // The stored signal is the detector's own, for an independent load of one trial.
  const TrialSpec spec = locate_trial("07_01", test::data_dir(), Format::Amc);
  const CycleDetection det = detect_cycles(load_amc(spec.path, parse_asf(spec.skeleton)));
  const auto angle = st.read_f64("/trials/07_01/leg_angle").data;
  REQUIRE(angle.size() == det.angle.size());
  for (std::size_t t = 0; t < angle.size(); ++t)
    if (std::isfinite(det.angle[t])) CHECK(angle[t] == det.angle[t]);
  const auto maxima = st.read_i64("/trials/07_01/maxima").data;
  CHECK(std::vector<std::int64_t>(det.maxima.begin(), det.maxima.end()) == maxima);
}

TEST_CASE("Ingest gives the same store bytes for --threads 1 and --threads 2", "[ingest][determinism][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  // The same name in two directories: a root names its parts after its own file name.
  fs::create_directories(tmp.path / "a");
  fs::create_directories(tmp.path / "b");
  REQUIRE(test::ingest(tmp / "a/s.h5", "", " --threads 1") == 0);
  REQUIRE(test::ingest(tmp / "b/s.h5", "", " --threads 2") == 0);
  const std::string a = test::store_bytes(tmp / "a/s.h5"), b = test::store_bytes(tmp / "b/s.h5");
  REQUIRE(a.size() > 100000);
  CHECK(a == b);
}

TEST_CASE_METHOD(IngestedStore, "Broken input files: exit code 2, the file and place named, the store left unchanged",
                 "[ingest][errors][real]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string amc = slurp((real / "asfamc/07/07_01.amc").string());
  const std::string bvh = slurp((real / "bvh/07/07_01.bvh").string());
  const std::string c3d = slurp((real / "c3d/07/07_01.c3d").string());
  struct Case {
    const char* name;
    const char* format;
    std::string file;  // relative to the fake data dir
    std::string bytes;
    const char* where;  // expected in the message ("" = just the file)
  };
  std::string unknown = amc, nonnum = amc, nan = amc, badbvh = bvh, absurd = bvh, magic = c3d;
  unknown.replace(unknown.find("lowerback"), 9, "lowerbacq");
  nonnum.replace(nonnum.find("rtibia ") + 7, 3, "x1y");
  nan.replace(nan.find("rtibia ") + 7, 3, "NaN");
  const std::size_t motion = badbvh.find("Frame Time:");
  const std::size_t row = badbvh.find('\n', motion) + 1;
  badbvh.insert(badbvh.find('\n', row), " 1.0");  // one channel too many on the first row
  absurd.replace(absurd.find("Frames:"), std::string("Frames: 317").size(), "Frames: 999999999");
  magic[1] = 0x51;
  std::string fast = bvh;  // 1e12 frames per second: crashed the cycle detector (SIGSEGV)
  fast.replace(fast.find("Frame Time: .0083333"), std::string("Frame Time: .0083333").size(), "Frame Time: 1e-12");
  const std::vector<Case> cases = {
      {"truncated AMC", "amc", "asfamc/07/07_01.amc", amc.substr(0, amc.size() * 2 / 3 + 5), "line"},
      {"unknown bone", "amc", "asfamc/07/07_01.amc", unknown, "line"},
      {"non-numeric token", "amc", "asfamc/07/07_01.amc", nonnum, "line"},
      {"NaN value", "amc", "asfamc/07/07_01.amc", nan, "line"},
      {"empty AMC", "amc", "asfamc/07/07_01.amc", "", ""},
      {"BVH channel count", "bvh", "bvh/07/07_01.bvh", badbvh, "line"},
      {"BVH absurd frame count", "bvh", "bvh/07/07_01.bvh", absurd, "line"},
      {"BVH frame rate 1e12", "bvh", "bvh/07/07_01.bvh", fast, "line 187: Frame Time '1e-12'"},
      {"empty BVH", "bvh", "bvh/07/07_01.bvh", "", ""},
      {"truncated C3D", "c3d", "c3d/07/07_01.c3d", c3d.substr(0, c3d.size() / 2), ""},
      {"wrong-magic C3D", "c3d", "c3d/07/07_01.c3d", magic, ""},
      {"empty C3D", "c3d", "c3d/07/07_01.c3d", "", ""},
  };
  for (const auto& c : cases) {
    INFO(c.name);
    test::TempDir data;
    fake_data(data, c.file, c.bytes);
    const std::string log = tmp / "log.txt";
    const int rc = test::run_cli(
        "ingest --store " + store + " --data " + data.path.string() + " --trials 07_01 --format " + c.format, log);
    const std::string msg = slurp(log);
    INFO(msg);
    CHECK(rc == 2);
    CHECK(msg.find(data / c.file) != std::string::npos);
    if (*c.where) CHECK(msg.find(c.where) != std::string::npos);
    CHECK(msg.find("internal error") == std::string::npos);
    CHECK(slurp(store) == before);
    CHECK_FALSE(has_temp_files(tmp.path));
  }
}

namespace {

/// 07_01.amc with its frames in reverse order (renumbered 1..N): a walk played backwards.
std::string reversed_amc(const std::string& amc) {
  std::string header;
  std::vector<std::string> frames;
  std::size_t pos = 0;
  while (pos < amc.size()) {
    std::size_t end = amc.find('\n', pos);
    if (end == std::string::npos) end = amc.size();
    std::string line = amc.substr(pos, end - pos + 1);
    pos = end + 1;
    std::string bare = line;
    while (!bare.empty() && (bare.back() == '\n' || bare.back() == '\r')) bare.pop_back();
    const bool number = !bare.empty() && bare.find_first_not_of("0123456789") == std::string::npos;
    if (number) frames.emplace_back();
    else if (frames.empty()) header += line;
    else frames.back() += line;
  }
  std::string out = header;
  for (std::size_t i = 0; i < frames.size(); ++i) out += std::to_string(i + 1) + "\n" + frames[frames.size() - 1 - i];
  return out;
}

}  // namespace

TEST_CASE_METHOD(IngestedStore, "Implausible motion ends ingest with exit 3, a backward walk is discarded",
                 "[ingest][errors][real]") {
  // Review D10 and D16 through the CLI. Frame 200 of 07_01.amc lies inside its one kept cycle.
  GAITFLOW_REQUIRE_DATA();
  const std::string amc = slurp((real / "asfamc/07/07_01.amc").string());
  auto data_dir_with = [&](const test::TempDir& data, const std::string& bytes) {
    fake_data(data, "asfamc/07/07_01.amc", bytes);
  };
  const std::string log = tmp / "log.txt";
  for (const auto& [bone, value] :
       {std::pair<std::string, std::string>{"root", "1e300"}, {"root", "1e6"}, {"rtibia", "1e300"}}) {
    INFO(bone << " = " << value << " in frame 200");
    std::string bad = amc;
    const std::size_t at = bad.find("\n" + bone + " ", bad.find("\n200\n")) + bone.size() + 2;
    bad.replace(at, bad.find_first_of(" \r\n", at) - at, value);
    test::TempDir data;
    data_dir_with(data, bad);
    const int rc = test::run_cli("ingest --store " + store + " --data " + data.path.string() + " --trials 07_01", log);
    const std::string msg = slurp(log);
    INFO(msg);
    CHECK(rc == 3);
    CHECK(msg.find("trial 07_01") != std::string::npos);
    CHECK(msg.find("implausible joint speed (joint '") != std::string::npos);
    CHECK(slurp(store) == before);
    CHECK_FALSE(has_temp_files(tmp.path));
  }
  // Played backwards: real motion, so not an error; the cycle is discarded with its reason.
  test::TempDir data;
  data_dir_with(data, reversed_amc(amc));
  const std::string back = tmp / "back.h5";
  REQUIRE(test::run_cli("ingest --store " + back + " --data " + data.path.string() + " --trials 07_01", log) == 0);
  CHECK(slurp(log).find("0 cycles kept") != std::string::npos);
  REQUIRE(test::run_cli("info " + back, log) == 0);
  INFO(slurp(log));
  CHECK(slurp(log).find("1 walking backwards") != std::string::npos);  // info wraps the rest
}

TEST_CASE("Usage errors are rejected before any work with exit code 2", "[ingest][errors]") {
  test::TempDir tmp;
  CHECK(test::run_cli("ingest --store " + tmp / "s.h5" + " --data " + tmp.path.string()) == 2);  // not a data dir
  CHECK(test::run_cli("ingest --store " + tmp / "s.h5" + " --trials 7-1") == 2);
  CHECK(test::run_cli("ingest --store " + tmp / "s.h5" + " --frame sideways") == 2);
  CHECK(test::run_cli("ingest --store " + tmp / "s.h5" + " --format xyz") == 2);
  CHECK(test::run_cli("ingest") == 2);
  CHECK_FALSE(fs::exists(tmp / "s.h5"));
}
