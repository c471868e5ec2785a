// CycleSource (cycle_source.hpp): X in memory or in an unnamed file read with pread.
#include "nodes/cycle_source.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>

#include "engine/errors.hpp"

namespace gaitflow {

namespace {

std::string errno_text(int e) { return std::strerror(e); }

void check_ids(const int* ids, std::size_t count, std::size_t N, const char* who) {
  for (std::size_t i = 0; i < count; ++i)
    if (ids[i] < 0 || static_cast<std::size_t>(ids[i]) >= N)
      throw UsageError(std::string(who) + ": cycle " + std::to_string(ids[i]) + " of " + std::to_string(N) +
                       " does not exist");
}

}  // namespace

void MatrixSource::gather(const int* ids, std::size_t count, double* out) const {
  check_ids(ids, count, rows(), "MatrixSource::gather");
  const std::size_t w = width();
  for (std::size_t i = 0; i < count; ++i) std::copy_n(X_->row(ids[i]).data(), w, out + i * w);
}

FileSource::FileSource(std::size_t width, const std::string& dir) : width_(width) {
  const std::string base = dir.empty() ? std::filesystem::temp_directory_path().string() : dir;
  std::string name = base + "/.gaitflow-cycles-XXXXXX";
  fd_ = ::mkstemp(name.data());
  if (fd_ < 0)
    throw StoreError(base + ": cannot create a temp file for the resampled cycles (" + errno_text(errno) + ")");
  ::unlink(name.c_str());  // the data lives as long as the descriptor
}

FileSource::~FileSource() {
  if (fd_ >= 0) ::close(fd_);
}

void FileSource::append(const double* data, std::size_t count) {
  const auto* p = reinterpret_cast<const unsigned char*>(data);
  std::size_t n = count * width_ * sizeof(double);
  auto offset = static_cast<off_t>(bytes());
  while (n > 0) {
    const ssize_t w = ::pwrite(fd_, p, n, offset);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0)
      throw StoreError("the resampled cycles' temp file: cannot write (" + errno_text(w < 0 ? errno : ENOSPC) + ")");
    p += w;
    n -= static_cast<std::size_t>(w);
    offset += w;
  }
  rows_ += count;
}

void FileSource::read(std::size_t row0, std::size_t count, double* out) const {
  if (row0 + count > rows_)
    throw UsageError("FileSource::read: rows " + std::to_string(row0) + " + " + std::to_string(count) + " of " +
                     std::to_string(rows_));
  auto* p = reinterpret_cast<unsigned char*>(out);
  std::size_t n = count * width_ * sizeof(double);
  auto offset = static_cast<off_t>(row0 * width_ * sizeof(double));
  while (n > 0) {
    const ssize_t r = ::pread(fd_, p, n, offset);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0)
      throw StoreError("the resampled cycles' temp file: cannot read it back (" +
                       errno_text(r < 0 ? errno : EIO) + ")");
    p += r;
    n -= static_cast<std::size_t>(r);
    offset += r;
  }
}

void FileSource::gather(const int* ids, std::size_t count, double* out) const {
  check_ids(ids, count, rows_, "FileSource::gather");
  for (std::size_t i = 0; i < count;) {
    std::size_t j = i + 1;  // a run of consecutive ids: one read
    while (j < count && ids[j] == ids[j - 1] + 1) ++j;
    read(static_cast<std::size_t>(ids[i]), j - i, out + i * width_);
    i = j;
  }
}

}  // namespace gaitflow
