#include "pipelines/figure_server.hpp"

#include <cerrno>
#include <chrono>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <fstream>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include "engine/errors.hpp"

extern char** environ;

namespace fs = std::filesystem;

namespace gaitflow::cli {

FigureServer::FigureServer(const std::string& store, const std::string& out, bool quiet, int jobs,
                           const FigureFormat& fmt)
    : script_(script_path("report.py", "GAITFLOW_REPORT_SCRIPT")) {
  if (!fs::exists(script_))
    throw UsageError("script not found: " + script_ + " (see `gaitflow report --help`)");
  fs::create_directories(out);
  timings_ = (fs::path(out) / (".report-timings." + std::to_string(::getpid()))).string();
  // The same clock as Python's time.monotonic (CLOCK_MONOTONIC).
  const double started =
      std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  const std::string python = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  std::vector<std::string> args{python,  script_, "--serve", "--store", store,      "--out",
                                out,     "--format", fmt.format, "--dpi", std::to_string(fmt.dpi),
                                "--timings", timings_, "--started", std::to_string(started)};
  if (quiet) args.emplace_back("--quiet");
  if (jobs > 0) {
    args.emplace_back("--jobs");
    args.push_back(std::to_string(jobs));
  }
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0)
    throw DataError(std::string("report: cannot make a socket pair: ") + std::strerror(errno));
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, sv[1], 0);  // dup2 clears CLOEXEC on the copy
  if (quiet) posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  const int rc = python.front() == '/' ? ::posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ)
                                       : ::posix_spawnp(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  ::close(sv[1]);
  if (rc != 0) {
    ::close(sv[0]);
    throw DataError("report: cannot start " + python + ": " + std::strerror(rc));
  }
  fd_ = sv[0];
  pid_ = pid;
}

FigureServer::~FigureServer() {
  if (pid_ < 0) return;
  if (fd_ >= 0) ::close(fd_);  // end of input before `finish`: the script stops drawing and writes no page
  (void)wait();
  std::error_code ec;
  fs::remove(timings_, ec);
}

void FigureServer::draw(const std::vector<std::string>& sections) {
  std::string line = "draw ";
  for (std::size_t i = 0; i < sections.size(); ++i) line += (i ? "," : "") + sections[i];
  line += "\n";
  // A script that has already stopped (a bad store) says why at finish(); nothing to do here.
  (void)::send(fd_, line.data(), line.size(), MSG_NOSIGNAL);
}

int FigureServer::wait() {
  int status = 0;
  while (::waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
  }
  pid_ = -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

void FigureServer::draw_rest() {
  if (fd_ < 0) return;
  static const char kFinish[] = "finish\n";
  (void)::send(fd_, kFinish, sizeof kFinish - 1, MSG_NOSIGNAL);
  ::close(fd_);
  fd_ = -1;
}

FigureTimings FigureServer::finish() {
  draw_rest();
  const int status = wait();
  FigureTimings t;
  std::ifstream in(timings_);
  for (std::string name; in >> name;) {
    double v = 0;
    in >> v;
    for (auto [n, p] : {std::pair{"start", &t.start}, {"figures", &t.figures}, {"processes", &t.processes},
                        {"reads", &t.reads}, {"drawing", &t.drawing}, {"savefig", &t.savefig},
                        {"after_finish", &t.after_finish}, {"report", &t.report}})
      if (name == n) *p = v;
  }
  in.close();
  std::error_code ec;
  fs::remove(timings_, ec);
  if (status == 1) throw DataError("report written, but some figures failed (see above)");
  if (status != 0) throw DataError("report script " + script_ + " failed (exit " + std::to_string(status) + ")");
  return t;
}

}  // namespace gaitflow::cli
