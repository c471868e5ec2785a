#include "engine/progress.hpp"

#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <condition_variable>
#include <cstdio>
#include <iostream>
#include <mutex>
#include <sstream>
#include <thread>

#include "engine/errors.hpp"
#include "engine/json.hpp"

namespace gaitflow::progress {

using Clock = std::chrono::steady_clock;

namespace {

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::string fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

int terminal_width() {
  winsize ws{};
  if (::ioctl(STDERR_FILENO, TIOCGWINSZ, &ws) == 0 && ws.ws_col >= 40) return ws.ws_col;
  return 100;
}

}  // namespace

std::string clock_text(double seconds) {
  const long s = seconds < 0 ? 0 : static_cast<long>(seconds + 0.5);
  char buf[32];
  if (s >= 3600) std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", s / 3600, s / 60 % 60, s % 60);
  else std::snprintf(buf, sizeof buf, "%ld:%02ld", s / 60, s % 60);
  return buf;
}

Mode parse_mode(const std::string& s) {
  if (s == "auto") return ::isatty(STDERR_FILENO) ? Mode::Tty : Mode::None;
  if (s == "tty") return Mode::Tty;
  if (s == "json") return Mode::Json;
  if (s == "none") return Mode::None;
  throw UsageError("--progress must be auto, tty, json or none, not '" + s + "'");
}

/// The process-wide sink: the settings, the open stages and the ticker thread.
struct Sink {
  std::mutex m;
  std::condition_variable cv;
  Settings s;
  Clock::time_point start = Clock::now();
  Stage* innermost = nullptr;
  bool line_drawn = false;
  bool stopping = false;
  bool stages = true;
  std::thread::id owner = std::this_thread::get_id();
  Clock::time_point last_json = Clock::now();
  std::thread ticker;

  std::ostream& out() { return s.out ? *s.out : std::cerr; }

  static std::string path(const Stage* st) {
    std::string p = st->name_;
    for (const Stage* q = st->parent_; q; q = q->parent_) p = q->name_ + " > " + p;
    return p;
  }

  static double eta(const Stage& st) {
    const std::size_t done = st.done(), total = st.total();
    if (total == 0 || done == 0 || done >= total) return 0;
    return st.elapsed() * static_cast<double>(total - done) / static_cast<double>(done);
  }

  std::string json_head(const char* event, const Stage& st) const {
    return std::string("{\"event\": \"") + event + "\", \"command\": \"" + json_escape(s.command) +
           "\", \"stage\": \"" + json_escape(st.name_) + "\", \"path\": \"" + json_escape(path(&st)) + "\"";
  }

  std::string json_counts(const Stage& st) const {
    return ", \"done\": " + std::to_string(st.done()) + ", \"total\": " + std::to_string(st.total()) +
           ", \"unit\": \"" + json_escape(st.unit_) + "\"";
  }

  void clear_line() {
    if (!line_drawn) return;
    out() << "\r\033[K" << std::flush;
    line_drawn = false;
  }

  // Called with `m` held.
  void render_tty() {
    if (!innermost || seconds_since(start) < s.tty_delay) return;
    const Stage& st = *innermost;
    const std::size_t done = st.done(), total = st.total();
    std::string right;
    if (total > 0) {
      const double f = std::min(1.0, static_cast<double>(done) / static_cast<double>(total));
      constexpr int kBar = 20;
      const int filled = static_cast<int>(f * kBar);
      right = " [" + std::string(static_cast<std::size_t>(filled), '#') + std::string(kBar - filled, '.') + "] " +
              fixed(100 * f, 0) + "% " + std::to_string(done) + "/" + std::to_string(total) +
              (st.unit_.empty() ? "" : " " + st.unit_) + "  " + clock_text(st.elapsed()) + " ETA " +
              clock_text(eta(st));
    } else {
      right = "  " + clock_text(st.elapsed()) + (done ? ", " + std::to_string(done) + " " + st.unit_ : "");
    }
    std::string left = (s.command.empty() ? "" : s.command + ": ") + path(&st);
    const std::size_t width = static_cast<std::size_t>(terminal_width()) - 1;
    if (!st.detail_.empty() && left.size() + right.size() + 2 < width)  // the detail as far as it fits
      right += (", " + st.detail_).substr(0, width - left.size() - right.size());
    if (left.size() + right.size() > width) {
      const std::size_t keep = width > right.size() + 4 ? width - right.size() - 4 : 0;
      left = "..." + left.substr(left.size() - std::min(keep, left.size()));
    }
    out() << "\r\033[K" << left << right << std::flush;
    line_drawn = true;
  }

  void render_json_progress() {
    if (!innermost || seconds_since(last_json) < 5 * s.interval) return;
    last_json = Clock::now();
    const Stage& st = *innermost;
    out() << json_head("progress", st) << json_counts(st) << ", \"elapsed\": " << fixed(st.elapsed(), 3)
          << ", \"eta\": " << fixed(eta(st), 3) << "}" << std::endl;
  }

  void tick_loop() {
    std::unique_lock lock(m);
    while (!stopping) {
      cv.wait_for(lock, std::chrono::duration<double>(s.interval));
      if (stopping) break;
      if (s.mode == Mode::Tty) render_tty();
      else if (s.mode == Mode::Json) render_json_progress();
    }
  }

  void stop_ticker() {
    {
      std::lock_guard lock(m);
      stopping = true;
    }
    cv.notify_all();
    if (ticker.joinable()) ticker.join();
    stopping = false;
  }
};

namespace {
Sink& sink() {
  static Sink* s = new Sink;  // never destroyed: stages may close during static destruction
  return *s;
}
}  // namespace

void configure(const Settings& settings) {
  Sink& k = sink();
  k.stop_ticker();
  {
    std::lock_guard lock(k.m);
    k.s = settings;
    if (k.s.quiet) k.s.mode = Mode::None;
    if (k.s.interval <= 0) k.s.interval = 0.2;
    k.start = Clock::now();
    k.last_json = k.start;
    k.line_drawn = false;
    k.stages = true;
    k.owner = std::this_thread::get_id();
  }
  if (k.s.mode != Mode::None) k.ticker = std::thread([&k] { k.tick_loop(); });
}

void finish(int exit_code) {
  Sink& k = sink();
  k.stop_ticker();
  std::lock_guard lock(k.m);
  k.clear_line();
  if (k.s.mode == Mode::Json)
    k.out() << "{\"event\": \"done\", \"command\": \"" << json_escape(k.s.command) << "\", \"exit\": " << exit_code
            << ", \"seconds\": " << fixed(seconds_since(k.start), 3) << "}" << std::endl;
  k.s.mode = Mode::None;
}

Mode mode() {
  Sink& k = sink();
  std::lock_guard lock(k.m);
  return k.s.mode;
}

bool quiet() {
  Sink& k = sink();
  std::lock_guard lock(k.m);
  return k.s.quiet;
}

void set_stages(bool enabled) {
  Sink& k = sink();
  std::lock_guard lock(k.m);
  k.stages = enabled;
}

void note(const std::string& line) {
  Sink& k = sink();
  std::lock_guard lock(k.m);
  if (k.s.quiet) return;
  k.clear_line();
  k.out() << line << "\n" << std::flush;
}

Stage::Stage(std::string name, std::size_t total, std::string unit)
    : name_(std::move(name)), unit_(std::move(unit)), total_(total), start_(Clock::now()) {
  Sink& k = sink();
  std::lock_guard lock(k.m);
  if (k.s.mode == Mode::None || !k.stages || std::this_thread::get_id() != k.owner) return;
  active_ = true;
  parent_ = k.innermost;
  k.innermost = this;
  if (k.s.mode == Mode::Json) k.out() << k.json_head("stage_start", *this) << k.json_counts(*this) << "}" << std::endl;
}

Stage::~Stage() {
  if (!active_) return;
  Sink& k = sink();
  std::lock_guard lock(k.m);
  if (k.innermost == this) k.innermost = parent_;
  if (k.s.mode == Mode::Json) {
    k.out() << k.json_head("stage_end", *this) << k.json_counts(*this) << ", \"seconds\": " << fixed(elapsed(), 3)
            << "}" << std::endl;
  } else if (k.s.mode == Mode::Tty) {
    k.clear_line();
    k.render_tty();  // the parent's bar, if any
  }
}

double Stage::elapsed() const { return seconds_since(start_); }

void Stage::set_detail(std::string detail) {
  Sink& k = sink();
  std::lock_guard lock(k.m);
  detail_ = std::move(detail);
}

}  // namespace gaitflow::progress
