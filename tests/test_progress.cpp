// Progress reporting: JSON events, the terminal bar, --quiet, and the CLI's global options.
#include <chrono>
#include <sstream>
#include <thread>
#include <vector>

#include "engine/errors.hpp"
#include "engine/progress.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;

namespace {

std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

progress::Settings settings(progress::Mode mode, std::ostream& os, double delay = 0) {
  progress::Settings s;
  s.mode = mode;
  s.command = "test";
  s.out = &os;
  s.tty_delay = delay;
  s.interval = 0.01;
  return s;
}

void pause_ms(int ms) { std::this_thread::sleep_for(std::chrono::milliseconds(ms)); }

}  // namespace

TEST_CASE("progress: parse_mode", "[progress]") {
  CHECK(progress::parse_mode("json") == progress::Mode::Json);
  CHECK(progress::parse_mode("tty") == progress::Mode::Tty);
  CHECK(progress::parse_mode("none") == progress::Mode::None);
  CHECK_THROWS_AS(progress::parse_mode("bar"), UsageError);
  CHECK(progress::clock_text(65) == "1:05");
  CHECK(progress::clock_text(3725) == "1:02:05");
}

TEST_CASE("progress: JSON events nest, count and end with done", "[progress]") {
  std::ostringstream os;
  progress::configure(settings(progress::Mode::Json, os));
  {
    progress::Stage outer("outer", 2, "items");
    {
      progress::Stage inner("inner", 10, "pairs");
      for (int i = 0; i < 4; ++i) inner.advance();
      pause_ms(150);  // > 5 intervals: at least one progress line
      inner.advance(6);
    }
    outer.advance(2);
  }
  progress::finish(3);
  const auto lines = lines_of(os.str());
  REQUIRE(lines.size() >= 6);
  for (const auto& l : lines) {
    CHECK(l.front() == '{');
    CHECK(l.back() == '}');
  }
  CHECK(lines[0].find("\"event\": \"stage_start\"") != std::string::npos);
  CHECK(lines[0].find("\"stage\": \"outer\"") != std::string::npos);
  CHECK(lines[1].find("\"path\": \"outer > inner\"") != std::string::npos);
  bool progress_line = false;
  for (const auto& l : lines)
    if (l.find("\"event\": \"progress\"") != std::string::npos) {
      progress_line = true;
      CHECK(l.find("\"done\": 4, \"total\": 10") != std::string::npos);
    }
  CHECK(progress_line);
  const std::string& inner_end = lines[lines.size() - 3];
  CHECK(inner_end.find("\"event\": \"stage_end\"") != std::string::npos);
  CHECK(inner_end.find("\"done\": 10, \"total\": 10, \"unit\": \"pairs\"") != std::string::npos);
  CHECK(lines[lines.size() - 2].find("\"done\": 2, \"total\": 2") != std::string::npos);
  CHECK(lines.back().find("\"event\": \"done\", \"command\": \"test\", \"exit\": 3") != std::string::npos);
}

TEST_CASE("progress: the terminal bar shows done/total and an ETA, after the delay only", "[progress]") {
  {
    std::ostringstream os;
    progress::configure(settings(progress::Mode::Tty, os));
    {
      progress::Stage st("align", 4, "pairs");
      st.advance(2);
      pause_ms(80);
    }
    progress::finish(0);
    const std::string out = os.str();
    CHECK(out.find("test: align [##########..........] 50% 2/4 pairs") != std::string::npos);
    CHECK(out.find("ETA") != std::string::npos);
    CHECK(out.size() >= 4);
    CHECK(out.substr(out.size() - 4) == "\r\033[K");  // the line is cleared at the end
  }
  {
    std::ostringstream os;
    progress::configure(settings(progress::Mode::Tty, os, 30.0));  // a command shorter than the delay
    {
      progress::Stage st("align", 4, "pairs");
      st.advance(4);
      pause_ms(60);
    }
    progress::finish(0);
    CHECK(os.str().empty());
  }
}

TEST_CASE("progress: quiet silences notes and stages, other threads' stages are silent", "[progress]") {
  std::ostringstream os;
  progress::Settings s = settings(progress::Mode::Json, os);
  s.quiet = true;
  progress::configure(s);
  CHECK(progress::mode() == progress::Mode::None);
  progress::note("hello");
  {
    progress::Stage st("x", 1);
    st.advance();
  }
  progress::finish(0);
  CHECK(os.str().empty());

  std::ostringstream os2;
  progress::configure(settings(progress::Mode::Json, os2));
  progress::note("a note");
  std::thread([] { progress::Stage st("from a worker", 1); }).join();
  progress::set_stages(false);
  { progress::Stage st("disabled", 1); }
  progress::finish(0);
  const auto lines = lines_of(os2.str());
  REQUIRE(lines.size() == 2);
  CHECK(lines[0] == "a note");
  CHECK(lines[1].find("\"event\": \"done\"") != std::string::npos);
}

TEST_CASE("progress: CLI --progress json, --quiet and the non-terminal default", "[progress][cli]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  const std::string store = dir / "p.h5", log = dir / "log";
  const std::string data = " --data " + test::data_dir();
  REQUIRE(test::run_cli("ingest --store " + store + data + " --trials 07_01,07_02,35_01 --progress json", log) == 0);
  std::string out = test::slurp(log);
  CHECK(out.find("{\"event\": \"stage_end\", \"command\": \"ingest\", \"stage\": \"ingest\", \"path\": \"ingest\", "
                 "\"done\": 3, \"total\": 3, \"unit\": \"trials\"") != std::string::npos);
  CHECK(out.find("{\"event\": \"done\", \"command\": \"ingest\", \"exit\": 0") != std::string::npos);

  // The option may also come before the command; the pairs count is N(N-1) of the cycles kept.
  REQUIRE(test::run_cli("--progress json sync --store " + store + " --D 20", log) == 0);
  out = test::slurp(log);
  const std::size_t at =
      out.find("\"event\": \"stage_end\", \"command\": \"sync\", \"stage\": \"all-pairs DSI, scope all\"");
  REQUIRE(at != std::string::npos);
  const std::size_t d = out.find("\"done\": ", at), t = out.find("\"total\": ", at);
  const long done = std::stol(out.substr(d + 8)), total = std::stol(out.substr(t + 9));
  CHECK(done == total);
  CHECK(total > 0);

  // Not a terminal (the log file) and no option: no progress at all; --quiet: stderr stays empty.
  REQUIRE(test::run_cli("sync --store " + store + " --D 21", log) == 0);
  out = test::slurp(log);
  CHECK(out.find("\"event\"") == std::string::npos);
  CHECK(out.find('\r') == std::string::npos);
  CHECK(out.find("wrote /sync/") != std::string::npos);  // results still print
  const std::string cmd =
      std::string(GAITFLOW_BINARY) + " sync -q --progress tty --store " + store + " --D 22 2>" + log + " >/dev/null";
  REQUIRE(std::system(cmd.c_str()) == 0);
  CHECK(test::slurp(log).empty());
  CHECK(test::run_cli("sync --store " + store + " --progress sometimes", log) == 2);
  CHECK(test::slurp(log).find("--progress must be auto, tty, json or none") != std::string::npos);
}
