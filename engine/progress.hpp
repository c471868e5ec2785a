#pragma once
// Progress of a running command: a terminal bar, JSON lines, or nothing.
//
// Pipelines open a `progress::Stage` around each long step (trials parsed, pairs aligned,
// tests scored) and call advance() from any thread; that is one relaxed atomic add, so the
// hooks cost nothing when progress is off. A ticker thread renders the innermost open stage
// (with its parents as a path: "paper > sync all > all-pairs") several times a second:
//   - Tty:  one self-rewriting status line on stderr with a bar, done/total, elapsed and ETA;
//           nothing is drawn before the command has run for `tty_delay` (1 s by default), so
//           short commands print no progress at all;
//   - Json: one JSON object per line: stage_start, progress (about once per second), stage_end,
//           and done (the command's exit code and wall time) from finish();
//   - None: nothing (the default; also what --quiet gives).
// Informational messages go through note(), which clears the bar first and is silenced by
// --quiet. Progress never changes results: it only reads counters.
#include <atomic>
#include <chrono>
#include <cstddef>
#include <iosfwd>
#include <string>

namespace gaitflow::progress {

enum class Mode { None, Tty, Json };

/// "auto" (Tty when stderr is a terminal, else None), "tty", "json" or "none"; throws UsageError.
Mode parse_mode(const std::string& s);

struct Settings {
  Mode mode = Mode::None;
  bool quiet = false;           ///< silence note() too
  std::string command;          ///< shown in front of the stages, e.g. "sync"
  std::ostream* out = nullptr;  ///< nullptr = std::cerr
  double tty_delay = 1.0;       ///< seconds before the first bar is drawn
  double interval = 0.2;        ///< seconds between redraws (Json: 5x this between progress lines)
};

/// Sets the process-wide sink and starts the ticker (when mode != None). Call once per command.
void configure(const Settings& s);
/// Stops the ticker, ends the bar's line and (Json) prints {"event": "done", ...}.
void finish(int exit_code);

Mode mode();
bool quiet();

/// Off: stages opened from now on are silent (a command with its own reporter, such as sweep,
/// whose points run pipelines in parallel). Stages are also silent when opened from a thread
/// other than the one that called configure().
void set_stages(bool enabled);

/// An informational line for the user (stderr); nothing under --quiet.
void note(const std::string& line);

/// One step of a command. Stages nest: a stage opened while another is open is its child.
/// Open and close stages from the thread that runs the command; advance() from anywhere.
class Stage {
 public:
  /// `total` = 0 when the amount of work is not known (the bar then shows elapsed time only).
  Stage(std::string name, std::size_t total = 0, std::string unit = "");
  ~Stage();
  Stage(const Stage&) = delete;
  Stage& operator=(const Stage&) = delete;

  void advance(std::size_t n = 1) { done_.fetch_add(n, std::memory_order_relaxed); }
  void set_done(std::size_t done) { done_.store(done, std::memory_order_relaxed); }
  void set_total(std::size_t total) { total_.store(total, std::memory_order_relaxed); }
  /// A short text the bar shows after the counts (e.g. sweep's "stages 3 computed / 1 reused");
  /// from any thread.
  void set_detail(std::string detail);

  const std::string& name() const { return name_; }
  std::size_t done() const { return done_.load(std::memory_order_relaxed); }
  std::size_t total() const { return total_.load(std::memory_order_relaxed); }
  const std::string& unit() const { return unit_; }
  double elapsed() const;

 private:
  std::string name_, unit_;
  std::string detail_;  ///< guarded by the sink's mutex
  std::atomic<std::size_t> done_{0}, total_{0};
  std::chrono::steady_clock::time_point start_;
  Stage* parent_ = nullptr;
  bool active_ = false;  ///< registered with the sink (false when progress is off)
  friend struct Sink;
};

/// "m:ss" or "h:mm:ss".
std::string clock_text(double seconds);

}  // namespace gaitflow::progress
