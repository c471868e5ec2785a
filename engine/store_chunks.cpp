// The store's compressed datasets written chunk by chunk, the filters run on every core: each
// chunk is gathered from the caller's row-major buffer, shuffled and deflated exactly as HDF5's
// own shuffle and deflate filters do it, in parallel, and handed to H5Dwrite_chunk in chunk
// order. The file is the one HDF5's filter pipeline would write (same filters in the dataset's
// creation list, same bytes per chunk, same order of allocation), so every HDF5 reader (h5py,
// h5dump, gaitflow itself) reads it as usual, and it is byte-identical for every thread count.
// HDF5 1.10 runs its filters on the calling thread only; deflate at ~50 MB/s was most of a
// large commit (issue 20: 0.5 s of a 3.8 s sync of 600 cycles).
#include <oneapi/tbb/parallel_pipeline.h>
#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"

namespace gaitflow::detail {

namespace {

/// One chunk on its way to the file: its index, then its filtered bytes and filter mask.
struct ChunkJob {
  std::size_t index = 0;
  std::vector<unsigned char> bytes;
  std::uint32_t mask = 0;  ///< bit i set: filter i of the pipeline skipped for this chunk
};

/// The chunk grid of a dataset: how many chunks each dimension has.
struct ChunkGrid {
  const std::vector<hsize_t>& shape;
  const std::vector<hsize_t>& chunk;
  std::vector<hsize_t> count;  ///< chunks per dimension
  std::size_t total = 1;

  ChunkGrid(const std::vector<hsize_t>& s, const std::vector<hsize_t>& c) : shape(s), chunk(c), count(s.size()) {
    for (std::size_t i = 0; i < s.size(); ++i) {
      count[i] = (s[i] + c[i] - 1) / c[i];
      total *= static_cast<std::size_t>(count[i]);
    }
  }
  /// Element coordinates of the first element of chunk `index` (chunks in row-major order, the
  /// order in which HDF5 itself visits them for a whole-dataset write).
  std::vector<hsize_t> origin(std::size_t index) const {
    std::vector<hsize_t> o(shape.size());
    for (std::size_t i = shape.size(); i-- > 0;) {
      o[i] = static_cast<hsize_t>(index % count[i]) * chunk[i];
      index /= count[i];
    }
    return o;
  }
};

/// The chunk's elements in chunk order, in a full-size chunk buffer: the parts past the
/// dataset's edge are zero (HDF5 stores edge chunks whole; readers never look at the padding).
void gather(const ChunkGrid& g, const std::vector<hsize_t>& origin, const unsigned char* data, std::size_t elem,
            std::vector<unsigned char>& out) {
  const std::size_t rank = g.shape.size();
  std::size_t chunk_elems = 1;
  for (hsize_t c : g.chunk) chunk_elems *= static_cast<std::size_t>(c);
  out.assign(chunk_elems * elem, 0);
  // Runs along the last dimension are contiguous in both buffers; walk the other dimensions.
  const std::size_t run = static_cast<std::size_t>(std::min(g.chunk[rank - 1], g.shape[rank - 1] - origin[rank - 1]));
  std::vector<hsize_t> at(rank, 0);  // position inside the chunk, last dimension always 0
  for (;;) {
    bool inside = true;
    std::size_t src = 0, dst = 0;
    for (std::size_t i = 0; i < rank; ++i) {
      const hsize_t x = origin[i] + at[i];
      inside = inside && x < g.shape[i];
      src = src * static_cast<std::size_t>(g.shape[i]) + static_cast<std::size_t>(x);
      dst = dst * static_cast<std::size_t>(g.chunk[i]) + static_cast<std::size_t>(at[i]);
    }
    if (inside) std::memcpy(out.data() + dst * elem, data + src * elem, run * elem);
    std::size_t i = rank - 1;  // next position: odometer over dimensions 0 .. rank-2
    for (;;) {
      if (i == 0) return;
      --i;
      if (++at[i] < g.chunk[i]) break;
      at[i] = 0;
    }
  }
}

/// HDF5's shuffle filter: byte j of element i goes to position j * n + i.
void shuffle(const std::vector<unsigned char>& in, std::size_t elem, std::vector<unsigned char>& out) {
  const std::size_t n = in.size() / elem;
  out.resize(in.size());
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < elem; ++j) out[j * n + i] = in[i * elem + j];
}

/// HDF5's deflate filter: compress2 at `level` into a buffer of compressBound() bytes, so the
/// output is kept even when it is larger than the input (random bits), as HDF5 1.10 keeps it.
/// Should compress2 fail, the chunk keeps the shuffled bytes with deflate (filter 1 of shuffle,
/// deflate) marked skipped, which is what HDF5 does with a failing optional filter.
void deflate_chunk(ChunkJob& job, std::vector<unsigned char>& shuffled, int level) {
  std::vector<unsigned char> out(compressBound(static_cast<uLong>(shuffled.size())));
  uLongf len = static_cast<uLongf>(out.size());
  const int rc = compress2(out.data(), &len, shuffled.data(), static_cast<uLong>(shuffled.size()), level);
  if (rc == Z_OK) {
    out.resize(len);
    job.bytes = std::move(out);
    job.mask = 0;
  } else {
    job.bytes = std::move(shuffled);
    job.mask = 1u << 1;
  }
}

}  // namespace

FilteredChunk filter_chunk(const void* data, std::size_t elem_size, const std::vector<hsize_t>& shape,
                           const std::vector<hsize_t>& chunk, std::size_t index, int level) {
  const ChunkGrid grid(shape, chunk);
  ChunkJob job;
  job.index = index;
  std::vector<unsigned char> raw, shuffled;
  gather(grid, grid.origin(index), static_cast<const unsigned char*>(data), elem_size, raw);
  if (level < 0) return FilteredChunk{std::move(raw), 0};  // no filters: the chunk as stored
  shuffle(raw, elem_size, shuffled);
  deflate_chunk(job, shuffled, level);
  return FilteredChunk{std::move(job.bytes), job.mask};
}

std::vector<unsigned char> unfilter_chunk(const FilteredChunk& c, std::size_t elem_size, const std::vector<hsize_t>& chunk) {
  std::size_t n = 1;
  for (hsize_t k : chunk) n *= static_cast<std::size_t>(k);
  std::vector<unsigned char> shuffled(n * elem_size), out(n * elem_size);
  if ((c.mask & (1u << 1)) != 0) {  // deflate skipped: the shuffled bytes as they are
    if (c.bytes.size() != shuffled.size()) throw std::logic_error("unfilter_chunk: a chunk of the wrong size");
    shuffled = c.bytes;
  } else {
    uLongf len = static_cast<uLongf>(shuffled.size());
    if (uncompress(shuffled.data(), &len, c.bytes.data(), static_cast<uLong>(c.bytes.size())) != Z_OK ||
        len != shuffled.size())
      throw std::logic_error("unfilter_chunk: a chunk that does not inflate to its size");
  }
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < elem_size; ++j) out[i * elem_size + j] = shuffled[j * n + i];
  return out;
}

bool compress_always() {
  const char* e = std::getenv("GAITFLOW_STORE_COMPRESSION");
  if (e == nullptr || *e == '\0' || std::string(e) == "auto") return false;
  if (std::string(e) == "always") return true;
  throw UsageError("GAITFLOW_STORE_COMPRESSION='" + std::string(e) + "': expected auto or always");
}

bool deflate_pays(const FilteredChunk& first, const std::vector<hsize_t>& shape, const std::vector<hsize_t>& chunk,
                  std::size_t elem_size) {
  if (first.mask != 0) return false;  // deflate failed or grew it
  std::size_t bytes = elem_size;
  for (std::size_t i = 0; i < shape.size(); ++i) bytes *= static_cast<std::size_t>(std::min(shape[i], chunk[i]));
  return 3 * first.bytes.size() <= 2 * bytes;
}

void write_chunks(hid_t dset, const std::string& file, const std::string& obj, const void* data, std::size_t elem_size,
                  const std::vector<hsize_t>& shape, const std::vector<hsize_t>& chunk, int level,
                  const FilteredChunk* first) {
  static_assert(std::endian::native == std::endian::little,
                "the chunks are written as raw little-endian bytes (the store's file types)");
  const ChunkGrid grid(shape, chunk);
  const auto* bytes = static_cast<const unsigned char*>(data);
  std::size_t next = 0;
  // At most two chunks (<= 1 MiB each) in flight per thread: memory stays bounded.
  const std::size_t tokens = 2 * static_cast<std::size_t>(oneapi::tbb::this_task_arena::max_concurrency());
  oneapi::tbb::parallel_pipeline(
      tokens,
      oneapi::tbb::make_filter<void, ChunkJob>(oneapi::tbb::filter_mode::serial_in_order,
                                               [&](oneapi::tbb::flow_control& fc) {
                                                 ChunkJob job;
                                                 if (next >= grid.total) fc.stop();
                                                 else job.index = next++;
                                                 return job;
                                               }) &
          oneapi::tbb::make_filter<ChunkJob, ChunkJob>(oneapi::tbb::filter_mode::parallel,
                                                       [&](ChunkJob job) {
                                                         FilteredChunk c =
                                                             job.index == 0 && first != nullptr
                                                                 ? *first
                                                                 : filter_chunk(bytes, elem_size, shape, chunk, job.index, level);
                                                         job.bytes = std::move(c.bytes);
                                                         job.mask = c.mask;
                                                         return job;
                                                       }) &
          oneapi::tbb::make_filter<ChunkJob, void>(oneapi::tbb::filter_mode::serial_in_order, [&](const ChunkJob& job) {
            const std::vector<hsize_t> offset = grid.origin(job.index);
            if (H5Dwrite_chunk(dset, H5P_DEFAULT, job.mask, offset.data(), job.bytes.size(), job.bytes.data()) < 0)
              fail_h5(file, obj, "cannot write dataset");
          }));
}

}  // namespace gaitflow::detail
