// ASF/AMC parsing and forward kinematics on real CMU trials and on broken inputs.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "nodes/asf_amc.hpp"
#include "nodes/body_model.hpp"
#include "nodes/detail/text_lines.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

Joints load_trial(const std::string& id) {
  const TrialSpec t = locate_trial(id, test::data_dir(), Format::Amc);
  return load_amc(t.path, parse_asf(t.skeleton));
}

double dist(const Joints& j, int t, int a, int b) { return (j.at(t, a) - j.at(t, b)).norm(); }

}  // namespace

TEST_CASE("AMC forward kinematics keeps every bone's length over a real trial", "[amc][fk][real]") {
  GAITFLOW_REQUIRE_DATA();
  const Joints j = load_trial("07_01");
  REQUIRE(j.frames() == 316);
  const std::pair<int, int> bones[] = {
      {joint::LHip, joint::LKnee},       {joint::LKnee, joint::LAnkle},     {joint::RHip, joint::RKnee},
      {joint::RKnee, joint::RAnkle},     {joint::LShoulder, joint::LElbow}, {joint::LElbow, joint::LWrist},
      {joint::RShoulder, joint::RElbow}, {joint::RElbow, joint::RWrist},    {joint::LHip, joint::RHip}};
  for (auto [a, b] : bones) {
    const double l0 = dist(j, 0, a, b);
    CHECK(l0 > 0.05);
    CHECK(l0 < 0.8);
    double worst = 0;
    for (int t = 0; t < j.frames(); ++t) worst = std::max(worst, std::abs(dist(j, t, a, b) - l0));
    INFO("joints " << a << "-" << b);
    CHECK(worst < 1e-9);
  }
  // The ASF lengths scaled to metres: 07's lfemur is 6.92462 units = 0.3906 m, ltibia 7.40507 = 0.4180 m.
  CHECK(dist(j, 0, joint::LHip, joint::LKnee) == Approx(6.92462 / 0.45 * 0.0254).epsilon(1e-9));
  CHECK(dist(j, 0, joint::LKnee, joint::LAnkle) == Approx(7.40507 / 0.45 * 0.0254).epsilon(1e-9));
}

TEST_CASE("AMC joints are anatomically arranged (Y up, head above pelvis above ankles)", "[amc][fk][real]") {
  GAITFLOW_REQUIRE_DATA();
  const Joints j = load_trial("02_01");
  for (int t = 0; t < j.frames(); t += 17) {
    CHECK(j.at(t, joint::Head).y() > j.at(t, joint::Neck).y());
    CHECK(j.at(t, joint::Neck).y() > j.at(t, joint::Pelvis).y());
    CHECK(j.at(t, joint::Pelvis).y() > j.at(t, joint::LKnee).y());
    CHECK(j.at(t, joint::LKnee).y() > j.at(t, joint::LAnkle).y());
    CHECK(j.at(t, joint::Pelvis).y() > 0.6);
    CHECK(j.at(t, joint::Pelvis).y() < 1.2);
  }
  // Derived joints are the means of their pairs.
  CHECK((j.at(5, joint::Pelvis) - 0.5 * (j.at(5, joint::LHip) + j.at(5, joint::RHip))).norm() < 1e-12);
  CHECK((j.at(5, joint::Neck) - 0.5 * (j.at(5, joint::LShoulder) + j.at(5, joint::RShoulder))).norm() < 1e-12);
}

TEST_CASE("AMC accepts CRLF and LF line endings with identical results", "[amc][parse]") {
  GAITFLOW_REQUIRE_DATA();
  const TrialSpec t = locate_trial("02_01", test::data_dir(), Format::Amc);  // CRLF original
  const std::string amc = text::read_file(t.path), asf = text::read_file(t.skeleton);
  REQUIRE(amc.find("\r\n") != std::string::npos);
  auto strip = [](std::string s) {
    std::erase(s, '\r');
    return s;
  };
  const Skeleton s1 = parse_asf_text(asf, "crlf.asf"), s2 = parse_asf_text(strip(asf), "lf.asf");
  const Joints a = load_amc_text(amc, s1, "crlf.amc"), b = load_amc_text(strip(amc), s2, "lf.amc");
  REQUIRE(a.frames() == b.frames());
  CHECK((a.xyz - b.xyz).cwiseAbs().maxCoeff() == 0.0);
}

TEST_CASE("Broken AMC input gives an InputError naming the file and line", "[amc][errors]") {
  GAITFLOW_REQUIRE_DATA();
  const TrialSpec t = locate_trial("07_01", test::data_dir(), Format::Amc);
  const Skeleton skel = parse_asf(t.skeleton);
  const std::string good = text::read_file(t.path);
  auto expect_error = [&](const std::string& txt, const std::string& needle) {
    try {
      (void)load_amc_text(txt, skel, "bad.amc");
      FAIL("no error for: " << needle);
    } catch (const InputError& e) {
      INFO(e.what());
      CHECK(std::string(e.what()).find("bad.amc:") == 0);
      CHECK((std::string(e.what()).find("line") != std::string::npos ||
             std::string(e.what()).find("frame") != std::string::npos));
      CHECK(std::string(e.what()).find(needle) != std::string::npos);
      CHECK(e.exit_code() == 2);
    }
  };
  // Truncated in the middle of the last frame.
  const std::size_t last = good.rfind("\n316\n");
  REQUIRE(last != std::string::npos);
  expect_error(good.substr(0, last + 60), "missing bone");
  // Unknown bone.
  std::string bad = good;
  bad.replace(bad.find("lowerback"), 9, "lowerbacq");
  expect_error(bad, "unknown bone 'lowerbacq'");
  // Non-numeric token.
  bad = good;
  bad.replace(bad.find("rtibia ") + 7, 3, "abc");
  expect_error(bad, "non-numeric token");
  // NaN and Inf.
  bad = good;
  bad.replace(bad.find("rtibia ") + 7, 3, "nan");
  expect_error(bad, "non-finite");
  bad = good;
  bad.replace(bad.find("rtibia ") + 7, 3, "inf");
  expect_error(bad, "non-finite");
  // Wrong value count.
  bad = good;
  bad.insert(bad.find("rtibia ") + 7, "1 ");
  expect_error(bad, "more than 1 values");
  // Empty file.
  expect_error("", "no frames");
  expect_error(":FULLY-SPECIFIED\n:DEGREES\n", "no frames");
}

TEST_CASE("Broken ASF input gives an InputError naming the file and line", "[asf][errors]") {
  CHECK_THROWS_AS(parse_asf_text("", "e.asf"), InputError);
  CHECK_THROWS_WITH(
      parse_asf_text(":root\n order TX TY TZ RX RY RZ\n:bonedata\n begin\n name a\n direction 1 x 0\n", "e.asf"),
      Catch::Contains("e.asf:line 6") && Catch::Contains("non-numeric"));
  CHECK_THROWS_WITH(parse_asf_text(":root\n:bonedata\n begin\n name a\n direction 1 0 0\n length 1\n end\n"
                                   ":hierarchy\n begin\n root b\n end\n",
                                   "e.asf"),
                    Catch::Contains("unknown bone 'b'"));
}

TEST_CASE("ASF/AMC errors echo a file's token cut short and with control bytes escaped", "[amc][asf][errors]") {
  // Review D11: a 10 MB token gave a 10 MB message; ESC ] 0 ; ... BEL reached the terminal raw.
  GAITFLOW_REQUIRE_DATA();
  const TrialSpec t = locate_trial("07_01", test::data_dir(), Format::Amc);
  const std::string asf = text::read_file(t.skeleton);
  const Skeleton skel = parse_asf_text(asf, "07.asf");
  const std::string good = text::read_file(t.path);
  const std::string huge(10'000'000, 'X'), digits(10'000'000, '1');
  const std::string escape = "\x1b]0;PWNED\x07\x1b[31mRED\x9b";
  auto message = [](auto&& parse) {
    try {
      parse();
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    FAIL("no InputError");
    return std::string();
  };
  auto safe = [](const std::string& m) {
    INFO(m.substr(0, 300));
    CHECK(m.size() < 200);
    // nothing raw for a terminal: printable ASCII only
    CHECK(std::all_of(m.begin(), m.end(), [](char c) { return c >= 0x20 && c < 0x7f; }));
  };
  std::string bad = good;
  bad.replace(bad.find("rtibia ") + 7, 3, digits);
  std::string m = message([&] { (void)load_amc_text(bad, skel, "bad.amc"); });
  safe(m);
  CHECK(m.find("non-numeric token '1111") != std::string::npos);
  CHECK(m.find("...' in rtibia") != std::string::npos);

  bad = good;
  bad.replace(bad.find("lowerback"), 9, huge);
  m = message([&] { (void)load_amc_text(bad, skel, "bad.amc"); });
  safe(m);
  CHECK(m.find("unknown bone 'XXXX") != std::string::npos);

  m = message([&] { (void)load_amc_text(escape + "\n" + good, skel, "bad.amc"); });
  safe(m);
  CHECK(m.find("'\\x1b]0;PWNED\\x07\\x1b[31mRED\\x9b' before the first frame number") != std::string::npos);

  std::string hier = asf;
  hier.replace(hier.find("root lhipjoint"), 4, "root " + huge);
  m = message([&] { (void)parse_asf_text(hier, "07.asf"); });
  safe(m);
  CHECK(m.find("hierarchy names unknown bone 'XXXX") != std::string::npos);

  std::string units = asf;
  units.replace(units.find("angle deg"), 9, "angle " + escape);
  m = message([&] { (void)parse_asf_text(units, "07.asf"); });
  safe(m);
  CHECK(m.find("unknown angle unit '\\x1b]0;PWNED") != std::string::npos);
}
