#include "pipelines/sync.hpp"

#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/task_arena.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <numeric>

#include "engine/config.hpp"
#include "engine/distributed.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/memory.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "engine/store_spill.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/resample.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/stages.hpp"

namespace gaitflow {

const char* scope_name(SyncScope s) { return name_of(kScopeNames, s); }
SyncScope parse_scope(const std::string& s) { return parse_enum(kScopeNames, s, "--scope"); }

void SyncParams::validate() const {
  if (b < 1 || b > kPostureDim) throw UsageError("--b must be in 1..36 (got " + std::to_string(b) + ")");
  if (F < 3) throw UsageError("--frames must be at least 3 (got " + std::to_string(F) + ")");
  if (F > kMaxFrames)
    throw UsageError("--frames must be at most " + std::to_string(kMaxFrames) + " (got " + std::to_string(F) + ")");
  gaitflow::validate(dsi(), F);
}

std::string sync_key(const SyncParams& p) {
  char buf[160];
  std::snprintf(buf, sizeof buf, "b%d_mu%s_D%d_F%d_%s_%s%s", p.b, key_number(p.mu).c_str(), p.D, p.F,
                boundary_name(p.boundary), scope_name(p.scope), p.precision == Precision::Float ? "_f32" : "");
  return buf;
}

TrainingSet read_training_set(const Store& store) { return read_training_set(store, 0); }

TrainingSet read_training_set(const Store& store, std::int64_t slice_rows) {
  TrainingSet s;
  TrainingSet labels = read_training_set(store, slice_rows, [&s](std::size_t, std::vector<RowMatrix>& cycles) {
    for (auto& p : cycles) s.postures.push_back(std::move(p));
  });
  labels.postures = std::move(s.postures);
  return labels;
}

TrainingSet read_training_set(const Store& store, std::int64_t slice_rows, const CycleSlices& each) {
  if (!store.exists("/postures/data")) throw DataError(store.path() + ": no postures (run `gaitflow ingest` first)");
  TrainingSet s;
  s.subject = store.read_i32("/cycles/subject").data;
  s.trial = store.read_strings("/cycles/trial");
  const RowMatrix closing = store.read_matrix("/postures/closing");
  const auto offsets = store.read_i64("/postures/offsets").data;
  const std::vector<hsize_t> shape = store.shape("/postures/data");
  const std::size_t N = s.subject.size();
  if (offsets.size() != N + 1 || static_cast<std::size_t>(closing.rows()) != N || shape.size() != 2 ||
      shape[1] != static_cast<hsize_t>(kPostureDim) || offsets.back() != static_cast<std::int64_t>(shape[0]))
    throw StoreError(store.path() + ": /postures and /cycles disagree in size (damaged store?)");
  if (N == 0) throw DataError(store.path() + ": the training set has no cycles");
  for (std::size_t i = 0; i < N; ++i)
    if (offsets[i + 1] - offsets[i] < 2 || offsets[i] < 0)
      throw StoreError(store.path() + ": /postures/offsets not increasing at row " + std::to_string(i) + " of /cycles");
  for (std::size_t i = 0; i < N; ++i) s.longest = std::max(s.longest, static_cast<int>(offsets[i + 1] - offsets[i]));
  // /postures/data in slices of whole cycles (2^20 rows are 300 MB), so that the command never
  // holds the postures twice (issue 19: 100,000 cycles are about 4 GB of them), read into one
  // buffer reused for every slice. `slice_rows` 0: an eighth of the rows, 4096 to 2^20 (a fresh
  // page costs a fault, ~10 us on the development VM: the paper set's postures read at once, 4.8
  // MB into fresh memory, were 16 of the sweep's serial start's CPU-ms; in slices 1.2 MB of them).
  if (slice_rows <= 0) slice_rows = std::clamp<std::int64_t>(offsets.back() / 8, 4096, std::int64_t{1} << 20);
  std::vector<RowMatrix> cycles;
  std::vector<double> buffer;
  for (std::size_t i0 = 0; i0 < N;) {
    std::size_t i1 = i0 + 1;
    while (i1 < N && offsets[i1 + 1] - offsets[i0] <= slice_rows) ++i1;
    const Eigen::Index rows = offsets[i1] - offsets[i0];
    grow_prefaulted(buffer, static_cast<std::size_t>(rows) * kPostureDim);
    store.read_matrix_rows("/postures/data", static_cast<hsize_t>(offsets[i0]), static_cast<hsize_t>(rows),
                           static_cast<hsize_t>(kPostureDim), buffer.data());
    const Eigen::Map<const RowMatrix> data(buffer.data(), rows, kPostureDim);
    cycles.resize(i1 - i0);
    const auto fill = [&](std::size_t i) {
      const Eigen::Index a = offsets[i] - offsets[i0], n = offsets[i + 1] - offsets[i];
      RowMatrix& p = cycles[i - i0];
      p.resize(n + 1, kPostureDim);
      prefault(p.data(), static_cast<std::size_t>(p.size()) * sizeof(double));
      p.topRows(n) = data.middleRows(a, n);
      p.row(n) = closing.row(static_cast<Eigen::Index>(i));
    };
    // Each cycle's matrix is fresh memory (a page fault per 4 KiB): filled on the task arena's
    // threads where there is one (a sweep's start: 10 CPU-ms for the paper set), isolated, so a
    // thread waiting here takes no other stage (which could wait for the store this load holds).
    if (oneapi::tbb::this_task_arena::current_thread_index() != oneapi::tbb::task_arena::not_initialized)
      oneapi::tbb::this_task_arena::isolate([&] { oneapi::tbb::parallel_for(i0, i1, fill); });
    else
      for (std::size_t i = i0; i < i1; ++i) fill(i);
    each(i0, cycles);
    i0 = i1;
  }
  return s;
}

Pca fit_training_pca(const TrainingSet& set) {
  // Each cycle without its closing row, in place (no copy of the postures).
  std::vector<const RowMatrix*> blocks;
  blocks.reserve(set.postures.size());
  for (const auto& p : set.postures) blocks.push_back(&p);
  return fit_pca(blocks, 1);
}

RowMatrix resample_set(const TrainingSet& set, const Pca& pca, int b, int F, int threads) {
  const std::size_t N = set.postures.size();
  RowMatrix out(static_cast<Eigen::Index>(N), static_cast<Eigen::Index>(F) * b);
  run_in_arena(threads, [&] {
    graph_for_each(N, 4 * static_cast<std::size_t>(effective_threads(threads)), [&](std::size_t i) {
      const RowMatrix r = project_and_resample(pca, set.postures[i], b, F);
      out.row(static_cast<Eigen::Index>(i)) = Eigen::Map<const Eigen::RowVectorXd>(r.data(), r.size());
    });
  });
  return out;
}

double matrix_row_sum(const RowMatrix& distance, Eigen::Index n) {
  double sum = 0;  // fixed order: m = 0..N-1, so the choice never depends on threads
  for (Eigen::Index m = 0; m < distance.cols(); ++m)
    if (m != n) sum += distance(n, m);
  return sum;
}

std::int64_t select_median(const RowMatrix& distance) {
  std::int64_t best = 0;
  double best_sum = 0;
  for (Eigen::Index n = 0; n < distance.rows(); ++n) {
    const double sum = matrix_row_sum(distance, n);
    if (n == 0 || sum < best_sum) {
      best = n;
      best_sum = sum;
    }
  }
  return best;
}

void SyncMedian::validate() const {
  median.validate();
  if (median.method == MedianMethod::Sampled && distances == DistancesMode::All)
    throw UsageError("--median sampled computes only some of the pairs: it cannot keep the matrix (--distances all)");
}

namespace {

/// The exact median from the whole matrix, held in memory (today's path; MPI shares it).
void median_from_matrix(SyncedSet& s) {
  s.median = select_median(s.distance);
  const auto N = static_cast<std::size_t>(s.distance.rows());
  s.median_info.median = s.median;
  s.median_info.row_sum = N ? matrix_row_sum(s.distance, s.median) : 0.0;
  s.median_info.pairs = N > 1 ? N * (N - 1) : 0;
  s.median_info.row_sums.resize(N);
  for (std::size_t n = 0; n < N; ++n) s.median_info.row_sums[n] = matrix_row_sum(s.distance, static_cast<Eigen::Index>(n));
}

}  // namespace

void median_streamed(SyncedSet& s, const RowMatrix& x, int F, int b, const DsiParams& dsi, int threads,
                     const AllPairsProgress& progress, const SyncMedian& how) {
  const std::size_t N = static_cast<std::size_t>(x.rows());
  if (!how.keep(N)) {
    s.median_info = exact_median(x, F, b, dsi, threads, progress);
  } else {
    auto spill = std::make_shared<MatrixSpill>(N, N, how.spill_dir);
    const int chunk = static_cast<int>(spill->band_rows());
    const int band = chunk >= 32 ? chunk : chunk * ((32 + chunk - 1) / chunk);
    MatrixSpill* sp = spill.get();
    const DistanceBandSink sink = [sp, chunk, N](int row0, int rows, const double* data) {
      for (int r = row0; r < row0 + rows; r += chunk) {
        const std::size_t count = std::min<std::size_t>(static_cast<std::size_t>(chunk), N - static_cast<std::size_t>(r));
        sp->add_band(static_cast<std::size_t>(r), count, data + static_cast<std::size_t>(r - row0) * N);
      }
    };
    s.median_info = exact_median(x, F, b, dsi, threads, progress, band, sink);
    s.distance_spill = std::move(spill);
  }
  s.median = s.median_info.median;
}

SyncedSet synchronize_set(RowMatrix resampled_in, std::vector<std::int64_t> cycles, int F, int b,
                          const DsiParams& dsi, int threads, const AllPairsProgress& progress, bool distributed,
                          const SyncMedian& how) {
  how.validate();
  SyncedSet s;
  s.cycles = std::move(cycles);
  s.resampled = std::move(resampled_in);
  const RowMatrix& resampled = s.resampled;
  s.median_options = how.median;
  const std::size_t N = static_cast<std::size_t>(resampled.rows());
  const bool shared = distributed && dist::size() > 1;
  if (how.median.method == MedianMethod::Sampled) {
    if (shared && !dist::is_root()) return s;  // the sampled search runs on rank 0 alone
    s.median_info = sampled_median(resampled, F, b, dsi, threads, how.median, progress);
    s.median = s.median_info.median;
  } else if (shared) {
    // Each rank computes its round-robin share of the blocks; rank 0 sums the shares (each cell
    // is one rank's value plus zeros: the single-process matrix bit for bit) and goes on alone.
    // The blocks are drawn in chunks from a counter on rank 0 (a rank on a slower or busier core
    // takes fewer); every block is still computed by exactly one rank.
    dist::WorkCounter counter;
    AllPairsShare share{dist::rank(), dist::size()};
    std::size_t chunks = 0;
    share.draw = [&] {
      ++chunks;
      return counter.next();
    };
    // Without a kept matrix (--distances none, or auto above kAutoKeepDistances) the ranks are
    // dealt whole bands of 32 rows instead and send only their rows' sums (N doubles, each one
    // rank's, zeros elsewhere): no rank holds the N x N matrix.
    const bool sums_only = !how.holds_matrix(N, true);
    if (sums_only)
      dist::set_work("all-pairs row sums: bands of 32 rows drawn from rank 0's counter, " + std::to_string(N) +
                     " cycles");
    else
      dist::set_work("all-pairs blocks (chunks of " + std::to_string(share.chunk) + " drawn from rank 0's counter) of " +
                     std::to_string(all_pairs_blocks(static_cast<int>(N), all_pairs_kernel(b, dsi))) + " (" +
                     std::to_string(N) + " cycles)");
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<double> sums;
    if (sums_only) sums = all_pairs_row_sums(resampled, F, b, dsi, threads, progress, 0, {}, share);
    else s.distance = all_pairs_distance(resampled, F, b, dsi, threads, progress, share);
    const auto t1 = std::chrono::steady_clock::now();
    dist::fault_point("all-pairs");
    counter.close();
    const std::size_t sent = dist::bytes_sent(), received = dist::bytes_received();
    if (sums_only) dist::sum_to_root(sums.data(), sums.size());
    else dist::sum_to_root(s.distance.data(), static_cast<std::size_t>(s.distance.size()));
    dist::set_work("");
    const auto seconds = [](auto from, auto to) { return std::to_string(std::chrono::duration<double>(to - from).count()); };
    dist::debug("sync: " + std::to_string(N) + " cycles: all-pairs " + (sums_only ? "row sums " : "") + "share " +
                seconds(t0, t1) + " s (" +
                std::to_string(chunks) + " chunks drawn), then the sum at rank 0 " +
                seconds(t1, std::chrono::steady_clock::now()) + " s (" + std::to_string(dist::bytes_sent() - sent) +
                " bytes sent, " + std::to_string(dist::bytes_received() - received) + " received)");
    if (!dist::is_root()) return s;
    if (sums_only) {
      s.median_info = median_of_row_sums(std::move(sums));
      s.median = s.median_info.median;
    } else {
      median_from_matrix(s);
    }
  } else if (how.matrix_in_memory(N)) {
    s.distance = all_pairs_distance(resampled, F, b, dsi, threads, progress);
    median_from_matrix(s);
  } else {
    median_streamed(s, resampled, F, b, dsi, threads, progress, how);
  }
  s.disparity.assign(N * static_cast<std::size_t>(F), 0);
  s.synchronized.resize(resampled.rows(), resampled.cols());
  const double* base = resampled.row(s.median).data();
  // Under MPI rank 0 does this alone while the other ranks wait: with their node's cores.
  if (shared) threads = dist::root_threads(threads);
  run_in_arena(threads, [&] {
    graph_for_each(N, 4 * static_cast<std::size_t>(effective_threads(threads)), [&](std::size_t m) {
      const auto r = static_cast<Eigen::Index>(m);
      synchronize_to_median(base, resampled.row(r).data(), static_cast<std::int64_t>(m) == s.median, F, b, dsi,
                            s.synchronized.row(r).data(), s.disparity.data() + m * static_cast<std::size_t>(F));
    });
  });
  return s;
}

void synchronize_to_median(const double* base, const double* xm, bool is_median, int F, int b, const DsiParams& dsi,
                           double* out, std::int32_t* disparity) {
  std::vector<int> path(static_cast<std::size_t>(F), 0);
  if (!is_median) dsi_path(base, xm, F, b, dsi, path);
  synchronize(xm, path, F, b, dsi.boundary, out);
  std::copy(path.begin(), path.end(), disparity);
}

double sync_memory_estimate(const SyncParams& p, std::size_t N, int threads, bool matrix) {
  const double n = static_cast<double>(N), F = p.F, b = p.b, D = p.D;
  return 8.0 * (6.0 * n * F * b + 0.5 * n * F + (matrix ? n * n : 0.0)) +
         8.0 * effective_threads(threads) * F * (F + 2.0 * D + 40.0);
}

double memory_limit() {
  if (const char* e = std::getenv("GAITFLOW_MEMORY_LIMIT"); e && *e) {
    char* end = nullptr;
    const double v = std::strtod(e, &end);
    if (end != e && *end == '\0' && std::isfinite(v) && v > 0) return v;
    throw UsageError(std::string("GAITFLOW_MEMORY_LIMIT must be a number of bytes > 0, not '") + e + "'");
  }
  double bytes = static_cast<double>(::sysconf(_SC_PHYS_PAGES)) * static_cast<double>(::sysconf(_SC_PAGE_SIZE));
  struct rlimit as {};
  if (::getrlimit(RLIMIT_AS, &as) == 0 && as.rlim_cur != RLIM_INFINITY)
    bytes = std::min(bytes, static_cast<double>(as.rlim_cur));
  return 0.75 * bytes;
}

namespace {

std::string megabytes(double bytes) {
  char buf[32];
  if (bytes < 1e9) std::snprintf(buf, sizeof buf, "%.0f MB", bytes / 1e6);
  else std::snprintf(buf, sizeof buf, "%.1f GB", bytes / 1e9);
  return buf;
}

}  // namespace

SyncParams resolve_frames(const Store& store, SyncParams p) {
  const bool longest = p.F == 0;
  if (longest) {
    if (!store.exists("/cycles/start")) throw DataError(store.path() + ": no cycles (run `gaitflow ingest` first)");
    const auto a = store.read_i64("/cycles/start").data, z = store.read_i64("/cycles/stop").data;
    std::int64_t F = 0;
    for (std::size_t i = 0; i < a.size(); ++i) F = std::max(F, z[i] - a[i]);
    if (F == 0) throw DataError(store.path() + ": the training set has no cycles");
    if (F > kMaxFrames)
      throw UsageError("--frames 0 means the longest training cycle, " + std::to_string(F) +
                       " frames here, more than the " + std::to_string(kMaxFrames) + " allowed: give --frames");
    p.F = static_cast<int>(F);
  }
  p.validate();
  return p;
}

SyncParams resolve_sync_params(const Store& store, SyncParams p, int threads, bool matrix, bool streamed) {
  const bool longest = p.F == 0;
  p = resolve_frames(store, p);
  const std::size_t N =
      store.exists("/cycles/subject") ? static_cast<std::size_t>(store.shape("/cycles/subject").at(0)) : 0;
  const double need = streamed ? stream_memory_estimate(p, N, threads, matrix)
                               : sync_memory_estimate(p, N, threads, matrix),
               limit = memory_limit();
  if (need > limit)
    throw UsageError("--frames " + std::to_string(p.F) + (longest ? " (the longest cycle)" : "") + " needs about " +
                     megabytes(need) + " of memory (" + std::to_string(N) + " cycles x F x b = " + std::to_string(p.b) +
                     " resampled values, and " + std::to_string(effective_threads(threads)) +
                     " threads x F x (F + 2D) DP cells), more than the " + megabytes(limit) +
                     " allowed (3/4 of this machine's memory; GAITFLOW_MEMORY_LIMIT sets it): use a smaller "
                     "--frames, --b or --threads");
  return p;
}

namespace {

void write_synced(StoreWriter& w, const std::string& g, const SyncedSet& s, int F, int b) {
  const auto N = static_cast<hsize_t>(s.cycles.size());
  const auto hF = static_cast<hsize_t>(F), hb = static_cast<hsize_t>(b);
  w.write(g + "/cycles", s.cycles);
  if (s.resampled_spill) w.write(g + "/resampled", *s.resampled_spill);
  else w.write(g + "/resampled", s.resampled, {N, hF, hb});
  const bool kept = s.distance_spill || s.distance.size() > 0 || N == 0;
  if (s.distance_spill) w.write(g + "/distance", *s.distance_spill);
  else if (kept) w.write(g + "/distance", s.distance);
  w.write_scalar(g + "/median", s.median);
  w.write(g + "/disparity", s.disparity, {N, hF});
  if (s.synchronized_spill) w.write(g + "/synchronized", *s.synchronized_spill);
  else w.write(g + "/synchronized", s.synchronized, {N, hF, hb});
  // How the median was found (docs/store.md): the method, its cost and the winner's exact D_n.
  const MedianResult& m = s.median_info;
  const bool sampled = s.median_options.method == MedianMethod::Sampled;
  w.create_group(g);
  w.set_attr(g, "distances", kept ? "all" : "none");
  w.set_attr(g, "median_method", name_of(kMedianMethodNames, s.median_options.method));
  w.set_attr(g, "median_pairs", static_cast<std::int64_t>(m.pairs));
  w.set_attr(g, "median_row_sum", m.row_sum);
  if (sampled) {
    w.set_attr(g, "median_confidence", s.median_options.confidence);
    w.set_attr(g, "median_seed", static_cast<std::int64_t>(s.median_options.seed));
    w.set_attr(g, "median_bound", median_bound_text(s.median_options.bound));
    w.set_attr(g, "median_rounds", static_cast<std::int64_t>(m.rounds));
    w.set_attr(g, "median_survivors", static_cast<std::int64_t>(m.survivors));
  } else if (m.row_sums.size() == s.cycles.size()) {
    w.write(g + "/row_sums", m.row_sums);
  }
}

}  // namespace

std::map<std::string, std::vector<std::int64_t>> sync_sets(const std::vector<int>& subject, SyncScope scope) {
  std::map<std::string, std::vector<std::int64_t>> sets;
  for (std::size_t i = 0; i < subject.size(); ++i) {
    sets[scope == SyncScope::All ? std::string("all") : subject_name(subject[i])].push_back(
        static_cast<std::int64_t>(i));
  }
  return sets;
}

void write_sync_group(StoreWriter& w, const std::string& key, const SyncParams& p,
                      const std::vector<std::pair<std::string, SyncedSet>>& sets) {
  const std::string g = "/sync/" + key;
  if (w.exists(g)) w.remove(g);
  w.create_group(g);
  w.set_attr(g, "b", static_cast<std::int64_t>(p.b));
  w.set_attr(g, "mu", p.mu);
  w.set_attr(g, "D", static_cast<std::int64_t>(p.D));
  w.set_attr(g, "F", static_cast<std::int64_t>(p.F));
  w.set_attr(g, "boundary", boundary_name(p.boundary));
  w.set_attr(g, "scope", scope_name(p.scope));
  w.set_attr(g, "precision", precision_name(p.precision));
  for (const auto& [name, s] : sets) write_synced(w, p.scope == SyncScope::All ? g : g + "/" + name, s, p.F, p.b);
}

void write_pca(StoreWriter& w, const Pca& pca) {
  if (w.exists("/pca")) w.remove("/pca");
  w.write("/pca/mean", std::vector<double>(pca.mean.data(), pca.mean.data() + pca.mean.size()));
  w.write("/pca/components", pca.components);
  w.write("/pca/eigenvalues",
          std::vector<double>(pca.eigenvalues.data(), pca.eigenvalues.data() + pca.eigenvalues.size()));
  w.write("/pca/explained_variance_ratio",
          std::vector<double>(pca.explained_variance_ratio.data(),
                              pca.explained_variance_ratio.data() + pca.explained_variance_ratio.size()));
  w.set_attr("/pca", "description", "row i of components is eigenvector i+1 (descending eigenvalue)");
}

SyncMedian sync_median_of(const SyncOptions& opt) {
  SyncMedian how;
  how.median = opt.median;
  how.distances = opt.distances;
  if (opt.median.method == MedianMethod::Sampled && opt.distances == DistancesMode::Auto)
    how.distances = DistancesMode::None;
  how.in_memory = false;
  how.spill_dir = spill_dir_beside(opt.store);
  how.validate();
  return how;
}

bool sync_group_serves(const Store& st, const std::string& key, const SyncMedian& how) {
  const std::string g = "/sync/" + key;
  if (!st.exists(g)) return false;
  std::vector<std::string> sets;
  if (st.exists(g + "/median")) sets.push_back(g);
  else
    for (const auto& n : st.list(g))
      if (st.is_group(g + "/" + n)) sets.push_back(g + "/" + n);
  for (const auto& sg : sets) {
    // --distances auto takes what is stored: the matrix is a by-product, not part of the result.
    if ((how.in_memory || how.distances == DistancesMode::All) && !st.exists(sg + "/distance")) return false;
    // Groups written before the median was recorded are exact.
    if (st.has_attr(sg, "median_method") && st.read_attr_string(sg, "median_method") != "exact") {
      if (how.median.method == MedianMethod::Exact) return false;
      // A sampled median serves a sampled request whose certificate it meets: stored with at
      // least the confidence asked for (the seed and the bound may differ; --force recomputes).
      if (!st.has_attr(sg, "median_confidence") || st.read_attr_double(sg, "median_confidence") < how.median.confidence)
        return false;
    }
  }
  return true;
}

SyncJob plan_sync(const SyncOptions& opt, bool estimate) {
  SyncJob job;
  job.plan = std::make_unique<StagePlan>();
  const Store in = Store::open_read(opt.store);
  const SyncMedian how = sync_median_of(opt);
  const auto N = in.exists("/cycles/subject") ? static_cast<std::size_t>(in.shape("/cycles/subject").at(0)) : 0;
  job.params = resolve_sync_params(in, opt.params, opt.threads,
                                   how.median.method == MedianMethod::Exact && how.holds_matrix(N, dist::size() > 1));
  Stages st(*job.plan, in, estimate);
  job.sync = st.sync(job.params, true, how);
  job.pca = st.pca();
  job.plan->target(job.pca);
  job.plan->target(job.sync, opt.force);
  job.plan->resolve(in);
  return job;
}

std::vector<std::pair<std::string, std::int64_t>> stored_medians(const Store& in, const std::string& key) {
  const std::string g = "/sync/" + key;
  std::vector<std::pair<std::string, std::string>> sets;  // name, group
  if (in.exists(g + "/median")) sets.emplace_back("all", g);
  else
    for (const auto& n : in.list(g))
      if (in.is_group(g + "/" + n)) sets.emplace_back(n, g + "/" + n);
  std::vector<std::pair<std::string, std::int64_t>> medians;
  for (const auto& [name, sg] : sets) {
    const auto cycles = in.read_i64(sg + "/cycles").data;
    const std::int64_t m = in.read_scalar_i64(sg + "/median");
    if (m >= 0 && static_cast<std::size_t>(m) < cycles.size())
      medians.emplace_back(name, cycles[static_cast<std::size_t>(m)]);
  }
  return medians;
}

bool sync_run_streams(const SyncOptions& opt) {
  const Store in = Store::open_read(opt.store);
  // Its usage errors first, as plan_sync gives them; each path then checks its own memory.
  (void)sync_median_of(opt);
  return sync_streams(opt, in, resolve_frames(in, opt.params));
}

SyncSummary run_sync(const SyncOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const auto t0 = std::chrono::steady_clock::now();
  if (sync_run_streams(opt)) return run_sync_streamed(opt);
  const SyncJob job = plan_sync(opt);
  SyncSummary sum;
  sum.key = sync_key(job.params);
  sum.F = job.params.F;
  sum.reused = job.plan->status(job.sync) == StageStatus::Reuse;
  sum.median_method = name_of(kMedianMethodNames, opt.median.method);
  const AllPairsShare share{dist::rank(), dist::size()};
  if (!sum.reused && share.count > 1 && dist::is_root())
    progress::note("sync: " + std::to_string(share.count) +
                   " ranks draw the all-pairs blocks of each set in chunks from a counter on rank 0; rank 0 sums "
                   "them and writes the store");
  StageRunOptions ro = command_run_options(opt.threads, opt.hooks);
  ro.commit_threads = dist::root_threads(opt.threads);  // rank 0 writes while the others wait
  StageRunner run(*job.plan, opt.store, ro);
  run.run();
  if (opt.hooks.cancelled()) throw Interrupted();  // stopped at a stage boundary: nothing is written
  const Pca& pca = run.get<Pca>(job.pca);
  sum.explained = pca.cumulative_explained();
  if (dist::is_root()) {
    const Store in = Store::open_read(opt.store);
    const CycleLabels labels = read_cycle_labels(in);
    if (!sum.reused) {
      for (const auto& [name, set] : run.get<SyncResult>(job.sync).sets) {
        sum.medians.emplace_back(name, set.cycles[static_cast<std::size_t>(set.median)]);
        sum.pairs += set.median_info.pairs;
      }
    } else {
      sum.medians = stored_medians(in, sum.key);
    }
    for (const auto& [name, row] : sum.medians) sum.median_names.push_back(cycle_name(labels, row));
  }
  if (!sum.reused && dist::is_root()) {
    progress::Stage write("write " + opt.store);
    const auto tw = std::chrono::steady_clock::now();
    run.commit();
    dist::debug("sync: commit " + std::to_string(std::chrono::duration<double>(std::chrono::steady_clock::now() - tw).count()) +
                " s, whole command so far " +
                std::to_string(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()) + " s");
  }
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace gaitflow
