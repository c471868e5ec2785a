// MatrixSpill (store_spill.hpp): a matrix's filtered chunks in an unnamed temp file, copied into
// the store at commit.
#include "engine/store_spill.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <utility>

#include <oneapi/tbb/parallel_for.h>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"

namespace gaitflow {

using namespace detail;

namespace {

int open_unnamed(const std::string& dir, const std::string& what) {
  const std::string base = dir.empty() ? std::filesystem::temp_directory_path().string() : dir;
  std::string name = base + "/.gaitflow-spill-XXXXXX";
  const int fd = ::mkstemp(name.data());
  if (fd < 0) throw StoreError(base + ": cannot create a temp file for " + what + " (" + describe_errno(errno) + ")");
  ::unlink(name.c_str());  // the data lives as long as the descriptor
  return fd;
}

void write_all(int fd, const unsigned char* p, std::size_t n, std::uint64_t offset, const std::string& what) {
  while (n > 0) {
    const ssize_t w = ::pwrite(fd, p, n, static_cast<off_t>(offset));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) throw StoreError(what + "'s temp file: cannot write (" + describe_errno(w < 0 ? errno : ENOSPC) + ")");
    p += w;
    n -= static_cast<std::size_t>(w);
    offset += static_cast<std::uint64_t>(w);
  }
}

void read_all(int fd, unsigned char* p, std::size_t n, std::uint64_t offset, const std::string& what) {
  while (n > 0) {
    const ssize_t r = ::pread(fd, p, n, static_cast<off_t>(offset));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) throw StoreError(what + "'s temp file: cannot read it back");
    p += r;
    n -= static_cast<std::size_t>(r);
    offset += static_cast<std::uint64_t>(r);
  }
}

}  // namespace

std::string spill_dir_beside(const std::string& store_path) {
  const std::string dir = std::filesystem::path(store_path).parent_path().string();
  return dir.empty() ? "." : dir;
}

MatrixSpill::MatrixSpill(std::size_t rows, std::size_t cols, const std::string& dir)
    : MatrixSpill({static_cast<hsize_t>(rows), static_cast<hsize_t>(cols)}, dir, "the distance matrix") {}

MatrixSpill::MatrixSpill(std::vector<hsize_t> shape, const std::string& dir, std::string what)
    : shape_(std::move(shape)), what_(std::move(what)) {
  if (shape_.size() < 2) throw std::logic_error("MatrixSpill: a dataset of rank >= 2");
  rows_ = static_cast<std::size_t>(shape_[0]);
  cols_ = 1;
  for (std::size_t k = 1; k < shape_.size(); ++k) cols_ *= static_cast<std::size_t>(shape_[k]);
  // The rule of the store's writes (store_write.cpp): chunked above the threshold, else contiguous.
  chunked_ = rows_ * cols_ * sizeof(double) > kStoreChunkThreshold;
  if (!chunked_) {
    band_ = std::max<std::size_t>(rows_, 1);
    small_.assign(rows_ * cols_, 0.0);
    small_rows_.assign(rows_, 0);
    return;
  }
  chunk_ = chunk_shape(shape_, sizeof(double));
  if (shape_.size() > 2 && !std::equal(chunk_.begin() + 1, chunk_.end(), shape_.begin() + 1))
    throw StoreError(what_ + ": rows of " + std::to_string(cols_) + " values are too wide to be spilled in bands");
  band_ = static_cast<std::size_t>(chunk_[0]);
  if (compress_always()) deflate_ = Deflate::Yes;
  entries_.resize((rows_ + band_ - 1) / band_ * col_chunks());
  fd_ = open_unnamed(dir, what_);
}

std::size_t MatrixSpill::col_chunks() const {
  return shape_.size() > 2 ? 1
                           : (cols_ + static_cast<std::size_t>(chunk_[1]) - 1) / static_cast<std::size_t>(chunk_[1]);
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
  std::vector<hsize_t> shape = shape_;  // the band's
  shape[0] = static_cast<hsize_t>(count);
  const std::size_t col_chunks = this->col_chunks();
  for (std::size_t j = 0; j < col_chunks; ++j) {
    const std::size_t index = row0 / band_ * col_chunks + j;
    Deflate deflate;
    {
      std::lock_guard lock(mutex_);
      deflate = deflate_;
    }
    // Filtered until the first chunk has decided (unfiltered again at the end if it says no).
    const bool filter = deflate != Deflate::No;
    FilteredChunk c = filter_chunk(data, sizeof(double), shape, chunk_, j, filter ? kDeflateLevel : -1);
    std::uint64_t offset = 0;
    {
      std::lock_guard lock(mutex_);
      if (index == 0 && deflate_ == Deflate::Unknown)
        deflate_ = deflate_pays(c, shape_, chunk_, sizeof(double)) ? Deflate::Yes : Deflate::No;
      offset = end_;
      end_ += c.bytes.size();
    }
    write_all(fd_, c.bytes.data(), c.bytes.size(), offset, what_);
    std::lock_guard lock(mutex_);
    entries_[index] = Entry{offset, c.bytes.size(), c.mask, true, filter};
  }
}

bool MatrixSpill::deflates() const {
  std::lock_guard lock(mutex_);
  return deflate_ == Deflate::Yes;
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
  if (!complete()) fail(file, obj, what_ + " is incomplete (a band was never computed)");
  const std::size_t col_chunks = this->col_chunks();
  const bool deflate = deflates();
  FilteredChunk buf;
  for (std::size_t i = 0; i < entries_.size(); ++i) {
    const Entry& e = entries_[i];
    buf.bytes.resize(static_cast<std::size_t>(e.size));
    buf.mask = e.mask;
    read_all(fd_, buf.bytes.data(), buf.bytes.size(), e.offset, what_);
    // Filtered before the first chunk said no: back to the gathered bytes.
    if (e.filtered && !deflate) buf = FilteredChunk{unfilter_chunk(buf, sizeof(double), chunk_), 0};
    std::vector<hsize_t> offset(shape_.size(), 0);
    offset[0] = static_cast<hsize_t>(i / col_chunks) * chunk_[0];
    if (shape_.size() == 2) offset[1] = static_cast<hsize_t>(i % col_chunks) * chunk_[1];
    if (H5Dwrite_chunk(dset, H5P_DEFAULT, buf.mask, offset.data(), buf.bytes.size(), buf.bytes.data()) < 0)
      fail_h5(file, obj, "cannot write dataset");
  }
}

void SpillRows::append(const double* rows, std::size_t count) {
  const std::size_t cols = spill_.cols();
  if (this->rows() + count > spill_.rows())
    throw StoreError("rows " + std::to_string(this->rows()) + " + " + std::to_string(count) + " of a spill of " +
                     std::to_string(spill_.rows()));
  pending_.insert(pending_.end(), rows, rows + count * cols);
  flush(false);
}

void SpillRows::finish() {
  if (rows() != spill_.rows())
    throw std::logic_error("SpillRows::finish: " + std::to_string(rows()) + " of " + std::to_string(spill_.rows()) +
                           " rows came");
  flush(true);
}

void SpillRows::flush(bool last) {
  const std::size_t cols = std::max<std::size_t>(spill_.cols(), 1), band = spill_.band_rows();
  const std::size_t have = pending_.size() / cols;
  const std::size_t bands = last ? (have + band - 1) / band : have / band;
  if (bands == 0) return;
  oneapi::tbb::parallel_for(std::size_t{0}, bands, [&](std::size_t j) {
    spill_.add_band(row0_ + j * band, std::min(band, have - j * band), pending_.data() + j * band * cols);
  });
  const std::size_t used = std::min(have, bands * band);
  pending_.erase(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(used * cols));
  row0_ += used;
}

}  // namespace gaitflow
