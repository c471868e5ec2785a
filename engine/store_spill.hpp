#pragma once
// A large float64 matrix written to the store while it is computed, never held whole in memory
// (issue 19 item 1: the N x N distance matrix of `sync --distances all`; the [N, F, b] sets of a
// streamed `sync` and the postures of `augment`).
//
// The producer hands over bands of whole rows as they finish (any order, from any thread); each
// band's chunks are gathered (and, where deflate pays, shuffled and deflated) at once, exactly
// as the store's own writes filter them (engine/store_chunks.cpp: the decision is taken on the
// first chunk, as there), and kept in an unnamed temp file beside the store. At
// commit, StoreWriter::write(obj, spill) creates the dataset with the store's creation list and
// hands the chunks to H5Dwrite_chunk in chunk order: the dataset and the file are byte for byte
// what write(obj, matrix) would have written, for every band order and thread count. Memory: one
// chunk (<= 1 MiB) per band being filtered, plus the chunk index.
#include <hdf5.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

namespace gaitflow {

/// The directory a spill beside `store_path` goes in: the store's own directory ("." for a bare
/// file name), so that the spill's disk is the store's.
std::string spill_dir_beside(const std::string& store_path);

class MatrixSpill {
 public:
  /// A rows x cols matrix. The temp file is made in `dir` (the store's directory, so that it
  /// holds what the store will hold; "" = the system temp directory) and unlinked at once: it
  /// disappears with the process, even a killed one. Throws StoreError when it cannot be made.
  MatrixSpill(std::size_t rows, std::size_t cols, const std::string& dir = "");
  /// A float64 dataset of any rank >= 2 (e.g. [N, F, b], issue 19: the resampled and synchronised
  /// sets of `sync` streamed), handed over in bands of whole rows of its first axis: rows() =
  /// shape[0], cols() = the product of the others. A rank above 2 must be chunked whole in the
  /// inner axes (true while one row, cols() doubles, fits in a chunk: up to 131,072 values);
  /// StoreError otherwise. `what` names the data in error messages.
  MatrixSpill(std::vector<hsize_t> shape, const std::string& dir, std::string what);
  ~MatrixSpill();
  MatrixSpill(const MatrixSpill&) = delete;
  MatrixSpill& operator=(const MatrixSpill&) = delete;

  std::size_t rows() const { return rows_; }
  std::size_t cols() const { return cols_; }
  /// The dataset's shape ({rows, cols} for the matrix constructor).
  const std::vector<hsize_t>& shape() const { return shape_; }
  /// The rows of a band: the chunk height of the store's chunking of [rows, cols] (whole rows up
  /// to 131,072 columns), or every row when the matrix is small enough to be stored contiguous.
  /// Bands start at multiples of it; the last one may be shorter.
  std::size_t band_rows() const { return band_; }
  /// Band [row0, row0 + count) of the matrix, row-major (count x cols values). row0 must be a
  /// multiple of band_rows() and count = min(band_rows(), rows - row0); each band once.
  /// Thread-safe (bands may come concurrently). Throws StoreError on a write failure (full disk).
  void add_band(std::size_t row0, std::size_t count, const double* data);
  /// Whether every band has been added.
  bool complete() const;
  /// Bytes the filtered chunks take in the temp file.
  std::uint64_t stored_bytes() const;

  // For StoreWriter::write(obj, spill) (engine/store_write.cpp).
  /// The store writes this matrix chunked (else contiguous, from small_data()).
  bool chunked() const { return chunked_; }
  /// Chunked: with shuffle + deflate (decided at the first chunk, as the store's writes decide;
  /// every chunk of a complete spill is then stored filtered or not accordingly).
  bool deflates() const;
  const std::vector<hsize_t>& chunk() const { return chunk_; }
  const std::vector<double>& small_data() const { return small_; }
  /// Hands every chunk to H5Dwrite_chunk on `dset`, in chunk order; `file`, `obj` name errors.
  void write_chunks(hid_t dset, const std::string& file, const std::string& obj) const;

 private:
  struct Entry {
    std::uint64_t offset = 0, size = 0;
    std::uint32_t mask = 0;
    bool present = false;
    bool filtered = false;  ///< shuffled + deflated (else the gathered bytes as stored)
  };
  enum class Deflate { Unknown, Yes, No };  ///< decided by the first chunk (deflate_pays)
  std::size_t rows_, cols_, band_ = 0;
  std::vector<hsize_t> shape_;
  std::string what_ = "the distance matrix";
  bool chunked_;
  std::vector<hsize_t> chunk_;
  std::vector<double> small_;  // the whole matrix when it is stored contiguous (<= 64 KiB)
  std::vector<char> small_rows_;
  int fd_ = -1;
  mutable std::mutex mutex_;
  std::uint64_t end_ = 0;  // bytes appended so far
  std::vector<Entry> entries_;
  Deflate deflate_ = Deflate::Unknown;
  std::size_t col_chunks() const;  // chunks across a band (1 above rank 2)
};

/// The rows of a MatrixSpill handed over in order, any number at a time (issue 19: `augment`'s
/// postures, a streamed `sync`'s sets): each whole band goes to the spill at once, its chunks
/// filtered in parallel on the calling task arena's threads; the rows of an unfinished band wait
/// for the next ones. Memory: one band plus the rows of one append.
class SpillRows {
 public:
  explicit SpillRows(MatrixSpill& spill) : spill_(spill) {}
  /// Appends `count` rows (count x spill.cols() values, row-major); StoreError past the last row.
  void append(const double* rows, std::size_t count);
  /// Hands over the last, short band; std::logic_error unless every row has come.
  void finish();
  std::size_t rows() const { return row0_ + pending_.size() / std::max<std::size_t>(spill_.cols(), 1); }

 private:
  void flush(bool last);
  MatrixSpill& spill_;
  std::vector<double> pending_;  // rows [row0_, rows())
  std::size_t row0_ = 0;
};

}  // namespace gaitflow
