// The store's compressed datasets written chunk by chunk, the filters run on every core: each
// chunk is gathered from the caller's row-major buffer, shuffled and deflated exactly as HDF5's
// own shuffle and deflate filters do it, in parallel, and handed to H5Dwrite_chunk in chunk
// order. The file is the one HDF5's filter pipeline would write (same filters in the dataset's
// creation list, same bytes per chunk, same order of allocation), so every HDF5 reader (h5py,
// h5dump, gaitflow itself) reads it as usual, and it is byte-identical for every thread count.
// HDF5 1.10 runs its filters on the calling thread only; deflate at ~50 MB/s was most of a
// large commit (issue 20: 0.5 s of a 3.8 s sync of 600 cycles).
#include <oneapi/tbb/parallel_pipeline.h>
#include <oneapi/tbb/task_arena.h>
#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cstdlib>
#include <cstring>
#include <mutex>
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

/// Inflates `in` into `out` (exactly `size` bytes): false when it does not inflate to that size.
bool inflate_exact(const std::vector<unsigned char>& in, std::vector<unsigned char>& out, std::size_t size) {
  out.resize(size);
  uLongf len = static_cast<uLongf>(size);
  return uncompress(out.data(), &len, in.data(), static_cast<uLong>(in.size())) == Z_OK && len == size;
}

/// The reverse of shuffle() for elements [e0, e1) of a chunk of `n` elements: element e (byte j
/// at j * n + e of `in`) to `to` + (e - e0) * elem.
void unshuffle_range(const unsigned char* in, std::size_t n, std::size_t elem, std::size_t e0, std::size_t e1,
                     unsigned char* to) {
  for (std::size_t j = 0; j < elem; ++j) {
    const unsigned char* plane = in + j * n;
    for (std::size_t e = e0; e < e1; ++e) to[(e - e0) * elem + j] = plane[e];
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
  std::vector<unsigned char> shuffled, out(n * elem_size);
  if ((c.mask & (1u << 1)) != 0) {  // deflate skipped: the shuffled bytes as they are
    if (c.bytes.size() != out.size()) throw std::logic_error("unfilter_chunk: a chunk of the wrong size");
    shuffled = c.bytes;
  } else if (!inflate_exact(c.bytes, shuffled, out.size())) {
    throw std::logic_error("unfilter_chunk: a chunk that does not inflate to its size");
  }
  unshuffle_range(shuffled.data(), n, elem_size, 0, n, out.data());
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

namespace {

/// A stored chunk on its way to the caller's rows: its index and raw (filtered) bytes.
struct RawChunk {
  hsize_t index = 0;
  std::vector<unsigned char> bytes;
  std::uint32_t mask = 0;
};

/// Chunk buffers for one read, reused: a fresh buffer of a chunk's size is fresh pages, and a
/// page fault costs microseconds (8 chunks of the postures: ~2,000 faults).
class BufferPool {
 public:
  std::vector<unsigned char> take(std::size_t n) {
    std::vector<unsigned char> b;
    {
      std::lock_guard lock(mutex_);
      if (!free_.empty()) {
        b = std::move(free_.back());
        free_.pop_back();
      }
    }
    b.resize(n);
    return b;
  }
  void give(std::vector<unsigned char>&& b) {
    std::lock_guard lock(mutex_);
    free_.push_back(std::move(b));
  }

 private:
  std::mutex mutex_;
  std::vector<std::vector<unsigned char>> free_;
};

/// Whether `dset` is chunked in whole rows with exactly the filters shuffle, deflate (in that
/// order) and a file type of `mem_type`; its chunk height if so, else 0.
hsize_t deflated_row_chunks(hid_t dset, hid_t mem_type, const std::vector<hsize_t>& shape) {
  if (shape.size() != 2) return 0;
  const Handle type(H5Dget_type(dset), H5Tclose);
  if (!type.valid() || H5Tequal(type.get(), mem_type) <= 0) return 0;
  const Handle dcpl(H5Dget_create_plist(dset), H5Pclose);
  if (!dcpl.valid() || H5Pget_layout(dcpl.get()) != H5D_CHUNKED) return 0;
  hsize_t chunk[2] = {0, 0};
  if (H5Pget_chunk(dcpl.get(), 2, chunk) != 2 || chunk[0] == 0 || chunk[1] != shape[1]) return 0;
  if (H5Pget_nfilters(dcpl.get()) != 2) return 0;
  const H5Z_filter_t want[2] = {H5Z_FILTER_SHUFFLE, H5Z_FILTER_DEFLATE};
  for (unsigned i = 0; i < 2; ++i) {
    unsigned flags = 0, config = 0;
    std::size_t nvalues = 8;
    unsigned values[8] = {};
    char name[64];
    if (H5Pget_filter2(dcpl.get(), i, &flags, &nvalues, values, sizeof name, name, &config) != want[i]) return 0;
  }
  return chunk[0];
}

}  // namespace

bool read_rows_deflated(hid_t dset, hid_t mem_type, const std::string& file, const std::string& obj,
                        const std::vector<hsize_t>& shape, hsize_t row0, hsize_t count, void* out) {
  const hsize_t rows_per_chunk = deflated_row_chunks(dset, mem_type, shape);
  if (rows_per_chunk == 0 || count == 0) return false;
  const std::size_t elem = H5Tget_size(mem_type), width = static_cast<std::size_t>(shape[1]);
  const std::size_t chunk_elems = static_cast<std::size_t>(rows_per_chunk) * width, chunk_bytes = chunk_elems * elem;
  const hsize_t first = row0 / rows_per_chunk, last = (row0 + count - 1) / rows_per_chunk;
  // Every chunk allocated (an unwritten one reads as the fill value: H5Dread's business).
  for (hsize_t c = first; c <= last; ++c) {
    const hsize_t offset[2] = {c * rows_per_chunk, 0};
    hsize_t size = 0;
    if (H5Dget_chunk_storage_size(dset, offset, &size) < 0 || size == 0) return false;
    if (size > compressBound(static_cast<uLong>(chunk_bytes))) return false;  // not ours (or damaged): H5Dread says
  }
  auto* dst = static_cast<unsigned char*>(out);
  const auto where = [&](hsize_t c) { return obj + " (chunk " + std::to_string(c) + ")"; };
  // Inflates and unshuffles chunk `raw` straight into the caller's rows of it (no HDF5 call).
  BufferPool pool;
  const auto decode = [&](RawChunk& raw) {
    std::vector<unsigned char> plain;
    struct Give {  // both buffers back to the pool, also on a throw
      BufferPool& pool;
      std::vector<unsigned char>& a;
      std::vector<unsigned char>& b;
      ~Give() {
        pool.give(std::move(a));
        pool.give(std::move(b));
      }
    } give{pool, raw.bytes, plain};
    const std::vector<unsigned char>* shuffled = &raw.bytes;
    if (!(raw.mask & (1u << 1))) {  // deflate applied
      plain = pool.take(chunk_bytes);
      if (!inflate_exact(raw.bytes, plain, chunk_bytes))
        fail(file, where(raw.index), "cannot read dataset: the chunk does not inflate to its size (damaged store?)");
      shuffled = &plain;
    } else if (raw.bytes.size() != chunk_bytes) {
      fail(file, where(raw.index), "cannot read dataset: the chunk is not of its size (damaged store?)");
    }
    const hsize_t c0 = raw.index * rows_per_chunk;
    const hsize_t r0 = std::max(c0, row0), r1 = std::min(c0 + rows_per_chunk, row0 + count);
    const std::size_t e0 = static_cast<std::size_t>(r0 - c0) * width, e1 = static_cast<std::size_t>(r1 - c0) * width;
    unsigned char* to = dst + static_cast<std::size_t>(r0 - row0) * width * elem;
    const unsigned char* in = shuffled->data();
    if (raw.mask & 1u) {  // shuffle skipped
      std::memcpy(to, in + e0 * elem, (e1 - e0) * elem);
      return;
    }
    unshuffle_range(in, chunk_elems, elem, e0, e1, to);
  };
  hsize_t next = first;
  const auto read_raw = [&] {
    RawChunk raw;
    raw.index = next++;
    const hsize_t offset[2] = {raw.index * rows_per_chunk, 0};
    hsize_t size = 0;
    if (H5Dget_chunk_storage_size(dset, offset, &size) < 0) fail_h5(file, where(raw.index), "cannot read dataset");
    raw.bytes = pool.take(static_cast<std::size_t>(size));
    if (H5Dread_chunk(dset, H5P_DEFAULT, offset, &raw.mask, raw.bytes.data()) < 0)
      fail_h5(file, where(raw.index), "cannot read dataset");
    return raw;
  };
  if (oneapi::tbb::this_task_arena::current_thread_index() == oneapi::tbb::task_arena::not_initialized) {
    while (next <= last) {  // no arena chosen: this thread only
      RawChunk raw = read_raw();
      decode(raw);
    }
    return true;
  }
  // The HDF5 calls in the serial first filter, one at a time; isolated, so that a thread waiting
  // here takes no task from outside (e.g. another stage that would wait for the caller's lock).
  const std::size_t tokens = 2 * static_cast<std::size_t>(oneapi::tbb::this_task_arena::max_concurrency());
  oneapi::tbb::this_task_arena::isolate([&] {
    oneapi::tbb::parallel_pipeline(
        tokens,
        oneapi::tbb::make_filter<void, RawChunk>(oneapi::tbb::filter_mode::serial_in_order,
                                                 [&](oneapi::tbb::flow_control& fc) {
                                                   if (next > last) {
                                                     fc.stop();
                                                     return RawChunk{};
                                                   }
                                                   return read_raw();
                                                 }) &
            oneapi::tbb::make_filter<RawChunk, void>(oneapi::tbb::filter_mode::parallel,
                                                     [&](RawChunk raw) { decode(raw); }));
  });
  return true;
}

}  // namespace gaitflow::detail
