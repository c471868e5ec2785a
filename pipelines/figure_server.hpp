#pragma once
// scripts/report.py --serve: the report's figures drawn while the caller still computes
// (`gaitflow paper`). The script starts at once (its matplotlib import overlaps the caller's
// work), draws each report section's figures in its worker processes as soon as draw() says the
// store holds them, and writes report.html at finish(). Destroyed unfinished (the caller
// failed), it ends the script without a page.
#include <string>
#include <vector>

#include "pipelines/python_scripts.hpp"

namespace gaitflow::cli {

/// What the figure step cost, as the script measured it (seconds).
struct FigureTimings {
  double start = 0;         ///< from the spawn to its drawing processes being ready (imports)
  double figures = 0;       ///< figures drawn
  double processes = 0;     ///< drawing processes
  double reads = 0;         ///< CPU seconds of the drawing processes in h5py (store reads)
  double drawing = 0;       ///< CPU seconds building the figures (matplotlib, numpy)
  double savefig = 0;       ///< CPU seconds in savefig (rendering and PNG encoding)
  double after_finish = 0;  ///< wall seconds from finish() to the last figure drawn
  double report = 0;        ///< wall seconds writing the manifest and report.html
};

class FigureServer {
 public:
  /// Starts scripts/report.py --serve for `store` (which need not exist yet) into `out`, with
  /// `jobs` drawing processes (0: the script's default, one per core up to 8).
  FigureServer(const std::string& store, const std::string& out, bool quiet, int jobs = 0,
               const FigureFormat& fmt = {});
  ~FigureServer();
  FigureServer(const FigureServer&) = delete;
  FigureServer& operator=(const FigureServer&) = delete;

  /// The store (as committed now) holds what these report sections show: draw their figures.
  void draw(const std::vector<std::string>& sections);
  /// The store holds everything now: draw the rest, then write report.html (without waiting;
  /// finish() waits). After it the script's page is written even if the caller fails.
  void draw_rest();
  /// Draws the rest (draw_rest(), if not said yet), waits for report.html; throws DataError as
  /// run_report() does.
  FigureTimings finish();

 private:
  int wait();
  int fd_ = -1;  // our end of the script's stdin (a socket: a dead script gives EPIPE, not SIGPIPE)
  int pid_ = -1;
  std::string timings_;
  std::string script_;
};

}  // namespace gaitflow::cli
