// MatrixSpill (store_spill.hpp): a matrix's filtered chunks in an unnamed temp file, copied into
// the store at commit.
#include "engine/store_spill.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"

namespace gaitflow {

using namespace detail;

namespace {

int open_unnamed(const std::string& dir) {
  const std::string base = dir.empty() ? std::filesystem::temp_directory_path().string() : dir;
  std::string name = base + "/.gaitflow-spill-XXXXXX";
  const int fd = ::mkstemp(name.data());
  if (fd < 0)
    throw StoreError(base + ": cannot create a temp file for the distance matrix (" + describe_errno(errno) + ")");
  ::unlink(name.c_str());  // the data lives as long as the descriptor
  return fd;
}

void write_all(int fd, const unsigned char* p, std::size_t n, std::uint64_t offset) {
  while (n > 0) {
    const ssize_t w = ::pwrite(fd, p, n, static_cast<off_t>(offset));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0)
      throw StoreError("the distance matrix's temp file: cannot write (" + describe_errno(w < 0 ? errno : ENOSPC) + ")");
    p += w;
    n -= static_cast<std::size_t>(w);
    offset += static_cast<std::uint64_t>(w);
  }
}

void read_all(int fd, unsigned char* p, std::size_t n, std::uint64_t offset) {
  while (n > 0) {
    const ssize_t r = ::pread(fd, p, n, static_cast<off_t>(offset));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) throw StoreError("the distance matrix's temp file: cannot read it back");
    p += r;
    n -= static_cast<std::size_t>(r);
    offset += static_cast<std::uint64_t>(r);
  }
}

}  // namespace

MatrixSpill::MatrixSpill(std::size_t rows, std::size_t cols, const std::string& dir) : rows_(rows), cols_(cols) {
  const std::vector<hsize_t> shape{static_cast<hsize_t>(rows), static_cast<hsize_t>(cols)};
  // The rule of the store's writes (store_write.cpp): chunked above the threshold, else contiguous.
  chunked_ = rows * cols * sizeof(double) > kStoreChunkThreshold;
  if (!chunked_) {
    band_ = std::max<std::size_t>(rows, 1);
    small_.assign(rows * cols, 0.0);
    small_rows_.assign(rows, 0);
    return;
  }
  chunk_ = chunk_shape(shape, sizeof(double));
  band_ = static_cast<std::size_t>(chunk_[0]);
  const std::size_t row_chunks = (rows + band_ - 1) / band_;
  const std::size_t col_chunks = (cols + static_cast<std::size_t>(chunk_[1]) - 1) / static_cast<std::size_t>(chunk_[1]);
  entries_.resize(row_chunks * col_chunks);
  fd_ = open_unnamed(dir);
}

MatrixSpill::~MatrixSpill() {
  if (fd_ >= 0) ::close(fd_);
}

void MatrixSpill::add_band(std::size_t row0, std::size_t count, const double* data) {
  if (row0 % band_ != 0 || row0 >= std::max<std::size_t>(rows_, 1) || count != std::min(band_, rows_ - row0))
    throw std::logic_error("MatrixSpill::add_band: rows " + std::to_string(row0) + " + " + std::to_string(count) +
                           " are not a band of " + std::to_string(band_));
  if (!chunked_) {
    std::lock_guard lock(mutex_);
    std::copy(data, data + count * cols_, small_.begin() + static_cast<std::ptrdiff_t>(row0 * cols_));
    std::fill(small_rows_.begin() + static_cast<std::ptrdiff_t>(row0),
              small_rows_.begin() + static_cast<std::ptrdiff_t>(row0 + count), 1);
    return;
  }
  const std::vector<hsize_t> shape{static_cast<hsize_t>(count), static_cast<hsize_t>(cols_)};
  const std::size_t col_chunks = (cols_ + static_cast<std::size_t>(chunk_[1]) - 1) / static_cast<std::size_t>(chunk_[1]);
  for (std::size_t j = 0; j < col_chunks; ++j) {
    FilteredChunk c = filter_chunk(data, sizeof(double), shape, chunk_, j, kDeflateLevel);
    std::uint64_t offset = 0;
    {
      std::lock_guard lock(mutex_);
      offset = end_;
      end_ += c.bytes.size();
    }
    write_all(fd_, c.bytes.data(), c.bytes.size(), offset);
    std::lock_guard lock(mutex_);
    entries_[row0 / band_ * col_chunks + j] = Entry{offset, c.bytes.size(), c.mask, true};
  }
}

bool MatrixSpill::complete() const {
  std::lock_guard lock(mutex_);
  if (!chunked_) return std::all_of(small_rows_.begin(), small_rows_.end(), [](char c) { return c != 0; });
  return std::all_of(entries_.begin(), entries_.end(), [](const Entry& e) { return e.present; });
}

std::uint64_t MatrixSpill::stored_bytes() const {
  std::lock_guard lock(mutex_);
  return chunked_ ? end_ : small_.size() * sizeof(double);
}

void MatrixSpill::write_chunks(hid_t dset, const std::string& file, const std::string& obj) const {
  if (!complete()) fail(file, obj, "the distance matrix is incomplete (a band was never computed)");
  const std::size_t col_chunks = (cols_ + static_cast<std::size_t>(chunk_[1]) - 1) / static_cast<std::size_t>(chunk_[1]);
  std::vector<unsigned char> buf;
  for (std::size_t i = 0; i < entries_.size(); ++i) {
    const Entry& e = entries_[i];
    buf.resize(static_cast<std::size_t>(e.size));
    read_all(fd_, buf.data(), buf.size(), e.offset);
    const hsize_t offset[2] = {static_cast<hsize_t>(i / col_chunks) * chunk_[0],
                               static_cast<hsize_t>(i % col_chunks) * chunk_[1]};
    if (H5Dwrite_chunk(dset, H5P_DEFAULT, e.mask, offset, buf.size(), buf.data()) < 0)
      fail_h5(file, obj, "cannot write dataset");
  }
}

}  // namespace gaitflow
