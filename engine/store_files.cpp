// The files of a store on disk (see store.hpp and docs/store.md, "Integrity"): symbolic-link
// resolution, the in-process writer claim, the `<target>.lock` flock, the temp file
// `<target>.tmp.<pid>.<random>` (its name, creation, copy and mode), the removal of such files
// left by killed processes, and fsync.
#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <random>
#include <set>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"

namespace fs = std::filesystem;

namespace gaitflow {
namespace detail {

/// fsync of a path (so the renamed file's data is on disk); `dir` opens a directory.
bool sync_path(const std::string& path, bool dir) {
  const int fd = ::open(path.c_str(), (dir ? O_DIRECTORY : 0) | O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  ::close(fd);
  return ok;
}

SyncFile::~SyncFile() {
  if (fd >= 0) ::close(fd);
}

void sync_all(std::vector<SyncFile>& files, const std::string& store) {
  constexpr std::size_t kMaxThreads = 16;
  std::vector<int> err(files.size(), 0);
  std::atomic<std::size_t> next{0};
  const auto work = [&] {
    for (std::size_t i = next++; i < files.size(); i = next++) err[i] = ::fsync(files[i].fd) == 0 ? 0 : errno;
  };
  std::vector<std::thread> helpers;
  try {
    while (helpers.size() + 1 < std::min(files.size(), kMaxThreads)) helpers.emplace_back(work);
  } catch (const std::system_error&) {  // no thread to be had: the calling thread syncs the rest
  }
  work();
  for (auto& t : helpers) t.join();
  for (std::size_t i = 0; i < files.size(); ++i)
    if (err[i] != 0) fail(store, files[i].unit, "cannot sync " + files[i].path + ": " + describe_errno(err[i]));
  files.clear();  // closes them
}

/// The file a store path names. A symbolic link (the last component; a chain of them) is followed
/// to the file it points to, which need not exist yet: writes replace that file, and the lock and
/// the temp file sit beside it, so the link keeps pointing at the updated store and two commands
/// that name the store through different links lock the same file.
std::string resolve_target(const std::string& path) {
  fs::path p(path);
  for (int hops = 0; hops < 40; ++hops) {
    std::error_code ec;
    const fs::file_status st = fs::symlink_status(p, ec);
    if (ec || !fs::is_symlink(st)) return p.string();
    const fs::path to = fs::read_symlink(p, ec);
    if (ec) fail(path, "", "cannot read symbolic link " + p.string() + ": " + ec.message());
    p = to.is_absolute() ? to : p.parent_path() / to;
  }
  fail(path, "", "too many levels of symbolic links");
}

/// The key of a store in the process's tables: its resolved target, absolute and normalised.
std::string store_key(const std::string& target) {
  std::error_code ec;
  const fs::path abs = fs::absolute(target, ec);
  return (ec ? fs::path(target) : abs).lexically_normal().string();
}

namespace {
/// Writers alive in this process, by resolved target. Two writers of one target in one process
/// would each commit over the other's work; the second is refused.
std::mutex& temps_mutex() {
  static std::mutex m;
  return m;
}
std::set<std::string>& live_temps() {
  static std::set<std::string> temps;
  return temps;
}
}  // namespace

/// Registers `target` (throws StoreError if a live writer of this process holds it); returns the
/// key to release.
std::string claim_temp(const std::string& target, const std::string& display) {
  const std::string key = store_key(target);
  const std::lock_guard<std::mutex> lock(temps_mutex());
  if (!live_temps().insert(key).second) {
    fail(display, "", "another writer of this store is already open in this process");
  }
  return key;
}

void release_temp(std::string& key) noexcept {
  if (key.empty()) return;
  const std::lock_guard<std::mutex> lock(temps_mutex());
  live_temps().erase(key);
  key.clear();  // never release twice: the name may belong to a newer writer by then
}

/// strerror, with a full disk or quota said in words a user acts on.
std::string describe_errno(int err) {
  if (err == ENOSPC) return "the disk is full (No space left on device)";
  if (err == EDQUOT) return "the disk quota is exceeded (Disk quota exceeded)";
  return std::strerror(err);
}

/// Takes an exclusive flock on `<target>.lock` (created if needed, never through a symbolic
/// link), waiting if another process holds it. Returns the descriptor.
int lock_store(const std::string& target, const std::string& display) {
  const std::string lock = target + ".lock";
  const int fd = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0644);
  if (fd < 0) {
    const int err = errno;
    throw StoreError(
        display + ": cannot open lock file " + lock + ": " +
        (err == ELOOP ? std::string("it is a symbolic link (refusing to follow it)") : describe_errno(err)));
  }
  if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return fd;
  if (errno == EWOULDBLOCK) {
    std::fprintf(stderr, "gaitflow: %s is being written by another gaitflow process; waiting for it\n",
                 display.c_str());
    int rc;
    while ((rc = ::flock(fd, LOCK_EX)) != 0 && errno == EINTR) {}
    if (rc == 0) return fd;
  }
  const int err = errno;
  ::close(fd);
  throw StoreError(display + ": cannot lock " + lock + ": " + std::strerror(err));
}

void unlock_store(int& fd) {
  if (fd >= 0) ::close(fd);  // closing the descriptor releases the flock
  fd = -1;
}

namespace {
/// A temp file's name is `<target>` + kTempInfix + `<pid>.<tag>`, the tag kTagLength characters of
/// kTagChars: create_temp makes such names, remove_stale_store_temp_files recognises them.
constexpr char kTempInfix[] = ".tmp.";
constexpr char kTagChars[] = "0123456789abcdefghijklmnopqrstuvwxyz";
constexpr std::size_t kTagLength = 8;

/// Eight characters from [0-9a-z], from the system's entropy source: the temp file's name is not
/// predictable from the pid.
std::string random_tag() {
  std::random_device rd;
  std::string s;
  for (std::size_t i = 0; i < kTagLength; ++i) s += kTagChars[rd() % (sizeof kTagChars - 1)];
  return s;
}
}  // namespace

/// The mode a new file gets by default, 0666 less the umask (read from /proc, since umask(2)
/// cannot read it without setting it, which other threads would see).
mode_t new_file_mode() {
  unsigned mask = 022;
  if (std::FILE* f = std::fopen("/proc/self/status", "r")) {
    char line[256];
    while (std::fgets(line, sizeof line, f) != nullptr)
      if (std::sscanf(line, "Umask: %o", &mask) == 1) break;
    std::fclose(f);
  }
  return static_cast<mode_t>(0666 & ~mask);
}

/// Creates a new, empty temp file `<target>.tmp.<pid>.<random>` beside `target`: exclusively
/// (O_CREAT|O_EXCL, which never follows a link at the name; O_NOFOLLOW says so twice), mode 0600.
/// Returns its descriptor and sets `temp` to its name.
int create_temp(const std::string& target, const std::string& display, std::string& temp) {
  for (int attempt = 0; attempt < 16; ++attempt) {
    temp = target + kTempInfix + std::to_string(::getpid()) + "." + random_tag();
    const int fd = ::open(temp.c_str(), O_RDWR | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
    if (fd >= 0) return fd;
    if (errno != EEXIST) fail(display, "", "cannot create " + temp + ": " + describe_errno(errno));
  }
  temp.clear();
  fail(display, "", "cannot create a temp file beside it (16 random names taken)");
}

/// Copies the content of `from` into the descriptor `to` (written from its start). Throws
/// StoreError naming `display` (a full disk says so).
void copy_into(const std::string& from, int to, const std::string& temp, const std::string& display) {
  const int in = ::open(from.c_str(), O_RDONLY | O_CLOEXEC);
  if (in < 0) fail(display, "", std::string("cannot open: ") + std::strerror(errno));
  std::vector<char> buf(std::size_t{1} << 20);
  for (;;) {
    ssize_t n = ::read(in, buf.data(), buf.size());
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int err = errno;
      ::close(in);
      fail(display, "", std::string("cannot read: ") + std::strerror(err));
    }
    if (n == 0) break;
    for (ssize_t off = 0; off < n;) {
      const ssize_t m = ::write(to, buf.data() + off, static_cast<std::size_t>(n - off));
      if (m < 0 && errno == EINTR) continue;
      if (m <= 0) {
        const int err = m < 0 ? errno : ENOSPC;
        ::close(in);
        fail(display, "", "cannot copy to " + temp + ": " + describe_errno(err));
      }
      off += m;
    }
  }
  ::close(in);
}

void copy_into_and_close(const std::string& from, int to, const std::string& temp, const std::string& display) {
  try {
    copy_into(from, to, temp, display);
  } catch (...) {
    ::close(to);
    throw;
  }
  ::close(to);
}

}  // namespace detail

using namespace detail;

std::vector<std::string> remove_stale_store_temp_files(const std::string& store) {
  std::vector<std::string> removed;
  const fs::path target(store);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const std::string prefix = target.filename().string() + kTempInfix;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.rfind(prefix, 0) != 0) continue;
    // <store>.tmp.<pid>.<8 of [0-9a-z]>, a writer's temp file (before: <store>.tmp.<pid>); a
    // distributed sweep's ranks make the same (their staged writers' root copies).
    const std::string rest = name.substr(prefix.size());
    const std::string pid = rest.substr(0, rest.find_first_not_of("0123456789"));
    const std::string tail = rest.substr(pid.size());
    const bool temp = tail.empty() || (tail.size() == 1 + kTagLength && tail[0] == '.' &&
                                       tail.find_first_not_of(kTagChars, 1) == std::string::npos);
    if (pid.empty() || pid.size() > 9 || !temp) continue;
    const long p = std::strtol(pid.c_str(), nullptr, 10);
    if (p <= 0 || p == static_cast<long>(::getpid())) continue;
    if (::kill(static_cast<pid_t>(p), 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to judge)
    std::error_code rm;
    if (fs::remove(e.path(), rm)) removed.push_back(e.path().string());
  }
  return removed;
}

}  // namespace gaitflow
