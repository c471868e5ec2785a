#pragma once
// The resampled set X (N cycles x F*b values, row i = cycle i) in memory or in a file on disk, for
// the median searches that need not hold it (issue 19: X of 100,000 cycles at F = 174, b = 10 is
// 1.4 GB). A file is read with pread, not mapped, so that the page cache it goes through is not
// counted in the process's resident memory.
#include <cstddef>
#include <string>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

/// Rows of X, read by index.
class CycleSource {
 public:
  virtual ~CycleSource() = default;
  virtual std::size_t rows() const = 0;   ///< N
  virtual std::size_t width() const = 0;  ///< F*b values a row
  /// The matrix itself when X is in memory (the searches then read it in place), else nullptr.
  virtual const RowMatrix* matrix() const { return nullptr; }
  /// Rows ids[0..count) into out (count x width values, row-major). Runs of consecutive ids are
  /// read at once. Throws UsageError for an id out of range, StoreError for a failed read.
  virtual void gather(const int* ids, std::size_t count, double* out) const = 0;
};

/// X in memory (not copied: `X` must outlive the source).
class MatrixSource final : public CycleSource {
 public:
  explicit MatrixSource(const RowMatrix& X) : X_(&X) {}
  std::size_t rows() const override { return static_cast<std::size_t>(X_->rows()); }
  std::size_t width() const override { return static_cast<std::size_t>(X_->cols()); }
  const RowMatrix* matrix() const override { return X_; }
  void gather(const int* ids, std::size_t count, double* out) const override;

 private:
  const RowMatrix* X_;
};

/// X in a file of raw float64 rows (native byte order, row-major, no header), written row by row
/// with append() and read with pread. The file is made in `dir` ("" = the system temp directory)
/// and unlinked at once, so it disappears with the process, even a killed one.
class FileSource final : public CycleSource {
 public:
  /// An empty set of rows of `width` values; throws StoreError when the file cannot be made.
  FileSource(std::size_t width, const std::string& dir = "");
  ~FileSource() override;
  FileSource(const FileSource&) = delete;
  FileSource& operator=(const FileSource&) = delete;

  std::size_t rows() const override { return rows_; }
  std::size_t width() const override { return width_; }
  void gather(const int* ids, std::size_t count, double* out) const override;
  /// Appends `count` rows (count x width values, row-major). Not concurrent with itself or gather.
  /// Throws StoreError on a write failure (a full disk).
  void append(const double* data, std::size_t count);
  /// Rows [row0, row0 + count) into out (count x width values).
  void read(std::size_t row0, std::size_t count, double* out) const;
  /// Bytes the file takes.
  std::size_t bytes() const { return rows_ * width_ * sizeof(double); }

 private:
  std::size_t width_, rows_ = 0;
  int fd_ = -1;
};

}  // namespace gaitflow
