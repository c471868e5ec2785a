// `gaitflow sync`, streamed (issue 19): the store's postures read slice by slice, never all in
// memory; X (N x F*b) in an unlinked file beside the store for the sampled median (in memory for
// the exact one, which reads every row N times); the synchronised set made in blocks of cycles;
// the two [N, F, b] sets compressed band by band into MatrixSpills as they come, so the commit
// writes them without holding them. Every dataset is bitwise the one the stage graph's in-memory
// path stores (sync.cpp): the same PCA fit over the same per-cycle blocks in the same order, the
// same resampling of each cycle, the same median searches and paths.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <numeric>

#include "engine/config.hpp"
#include "engine/distributed.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "engine/store_spill.hpp"
#include "nodes/cycle_source.hpp"
#include "nodes/resample.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/stages.hpp"
#include "pipelines/sync.hpp"

namespace gaitflow {

namespace {

/// Rows of /postures/data read at once (GAITFLOW_SYNC_SLICE_ROWS for tests): 2^17 rows, 38 MB
/// (and as much again for the per-cycle copies).
std::size_t slice_rows() { return env_count("GAITFLOW_SYNC_SLICE_ROWS", std::size_t{1} << 17); }
/// Cycles synchronised at once (GAITFLOW_SYNC_BLOCK for tests): 2,048, 28 MB of X at F*b = 1,740.
std::size_t block_cycles() { return env_count("GAITFLOW_SYNC_BLOCK", 2048); }

void throw_if_cancelled(const SyncOptions& opt) {
  if (opt.hooks.cancelled()) throw Interrupted();
}

/// fit_training_pca of the store's training set, read slice by slice (twice: the fit's passes).
Pca fit_streamed_pca(const Store& in, std::size_t N) {
  const PcaBlocks blocks = [&in](const PcaBlock& f) {
    read_training_set(in, static_cast<std::int64_t>(slice_rows()), [&f](std::size_t, std::vector<RowMatrix>& cycles) {
      for (const RowMatrix& p : cycles) f(p);
    });
  };
  return fit_pca(blocks, 1, N > 1);
}

/// Resamples every cycle (resample_set's, cycle by cycle) into the spill of /resampled and into X:
/// `memory` (exact) or `file` (sampled).
void resample_streamed(const Store& in, const Pca& pca, const SyncParams& p, const SyncOptions& opt, MatrixSpill& spill,
                       RowMatrix* memory, FileSource* file, progress::Stage& stage) {
  const auto w = static_cast<Eigen::Index>(p.F) * p.b;
  SpillRows rows(spill);
  run_in_arena(opt.threads, [&] {
    const std::size_t in_flight = 4 * static_cast<std::size_t>(effective_threads(opt.threads));
    read_training_set(in, static_cast<std::int64_t>(slice_rows()), [&](std::size_t i0, std::vector<RowMatrix>& cycles) {
      throw_if_cancelled(opt);
      RowMatrix block(static_cast<Eigen::Index>(cycles.size()), w);
      graph_for_each(cycles.size(), in_flight, [&](std::size_t k) {
        const RowMatrix r = project_and_resample(pca, cycles[k], p.b, p.F);
        block.row(static_cast<Eigen::Index>(k)) = Eigen::Map<const Eigen::RowVectorXd>(r.data(), r.size());
        stage.advance();
      });
      rows.append(block.data(), cycles.size());
      if (memory) memory->middleRows(static_cast<Eigen::Index>(i0), block.rows()) = block;
      else file->append(block.data(), cycles.size());
    });
    rows.finish();
  });
}

/// Every cycle synchronised to the median (synchronize_set's paths), in blocks of cycles read
/// from X: the disparities into s, the synchronised rows into the spill of /synchronized.
void synchronize_streamed(const CycleSource& X, const SyncParams& p, const SyncOptions& opt, SyncedSet& s,
                          MatrixSpill& spill, progress::Stage& stage) {
  const std::size_t N = X.rows(), w = X.width(), F = static_cast<std::size_t>(p.F);
  const DsiParams dsi = p.dsi();
  std::vector<double> base(w);
  const int median = static_cast<int>(s.median);
  X.gather(&median, 1, base.data());
  s.disparity.assign(N * F, 0);
  SpillRows rows(spill);
  const std::size_t block = block_cycles();
  run_in_arena(opt.threads, [&] {
    const std::size_t in_flight = 4 * static_cast<std::size_t>(effective_threads(opt.threads));
    std::vector<int> ids;
    for (std::size_t i0 = 0; i0 < N; i0 += block) {
      throw_if_cancelled(opt);
      const std::size_t n = std::min(block, N - i0);
      ids.resize(n);
      std::iota(ids.begin(), ids.end(), static_cast<int>(i0));
      std::vector<double> x(n * w), out(n * w);
      X.gather(ids.data(), n, x.data());
      graph_for_each(n, in_flight, [&](std::size_t k) {
        const std::size_t m = i0 + k;
        synchronize_to_median(base.data(), x.data() + k * w, static_cast<std::int64_t>(m) == s.median, p.F, p.b,
                              dsi, out.data() + k * w, s.disparity.data() + m * F);
        stage.advance();
      });
      rows.append(out.data(), n);
    }
    rows.finish();
  });
}

}  // namespace

double stream_memory_estimate(const SyncParams& p, std::size_t N, int threads, bool exact) {
  const double n = static_cast<double>(N), F = p.F, b = p.b, D = p.D;
  // A slice holds whole cycles of about 150 postures (walking at 120 Hz).
  const double slice = std::min(static_cast<double>(slice_rows()), 150.0 * n);
  const double block = static_cast<double>(std::min(block_cycles(), N));
  return 8.0 * ((exact ? n * F * b : 0.0) + 0.5 * n * F + kPostureDim * n + 2.0 * kPostureDim * slice +
                3.0 * block * F * b) +
         8.0 * effective_threads(threads) * F * (F + 2.0 * D + 40.0);
}

bool sync_streams(const SyncOptions& opt, const Store& st, const SyncParams& p) {
  if (opt.stream == SyncStream::Off) return false;
  const bool can = dist::size() <= 1 && p.scope == SyncScope::All;
  if (opt.stream == SyncStream::On) {
    if (!can)
      throw UsageError(
          "--stream on synchronises one set (--scope all) in one process: not with --scope subject or "
          "under MPI (use --stream off)");
    return true;
  }
  if (!can || !st.exists("/postures/data") || !st.exists("/cycles/subject")) return false;
  // What streaming saves: the postures and the sets (the DP rows of the threads are the same).
  const double postures = 8.0 * kPostureDim * static_cast<double>(st.shape("/postures/data").at(0));
  const auto N = static_cast<std::size_t>(st.shape("/cycles/subject").at(0));
  return postures + sync_memory_estimate(p, N, 0, false) - sync_memory_estimate(p, 0, 0, false) > kStreamAboveBytes;
}

std::string streamed_sync_plan(const SyncOptions& opt) {
  const SyncMedian how = sync_median_of(opt);
  const bool exact = how.median.method == MedianMethod::Exact;
  const Store in = Store::open_read(opt.store);
  const SyncParams p = resolve_frames(in, opt.params);
  const auto N = static_cast<std::size_t>(in.shape("/cycles/subject").at(0));
  const std::string key = sync_key(p);
  const bool has_pca = pca_stored(in);
  const bool reuse = !opt.force && has_pca && sync_group_serves(in, key, how);  // as run_sync_streamed
  char mem[64];
  std::snprintf(mem, sizeof mem, "%.0f MB", stream_memory_estimate(p, N, opt.threads, exact) / 1e6);
  std::string t = "gaitflow sync: streamed (--stream " + std::string(name_of(kStreamNames, opt.stream)) +
                  "; it runs no stage graph), /sync/" + key + ", " + std::to_string(N) + " cycles, peak about " +
                  mem + "\n";
  if (reuse) return t + "   /sync/" + key + " is stored and serves this request: reused, nothing computed\n";
  const std::string x = exact ? "X in memory" : "X in a file beside the store";
  t += std::string("   1 pca          ") + (has_pca ? "read /pca" : "fitted from /postures/data in slices") + "\n";
  t += "   2 resample     the postures read slice by slice, " + x + "\n";
  t += std::string("   3 median       ") +
       (exact ? "all-pairs DSI, " + std::to_string(N > 1 ? N * (N - 1) : 0) + " ordered pairs (row sums streamed)"
              : "sampled median (bounds, then exact row sums of the survivors)") +
       "\n";
  t += "   4 synchronise  in blocks onto the median; both [N, F, b] sets compressed as they come\n";
  t += "   5 write        /sync/" + key + (has_pca ? "" : " and /pca") + " in one commit\n";
  return t;
}

SyncSummary run_sync_streamed(const SyncOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const auto t0 = std::chrono::steady_clock::now();
  const SyncMedian how = sync_median_of(opt);
  const bool exact = how.median.method == MedianMethod::Exact;
  SyncSummary sum;
  sum.median_method = name_of(kMedianMethodNames, how.median.method);
  Pca pca;
  bool fitted = false;
  SyncParams p;
  SyncedSet set;
  {
    const Store in = Store::open_read(opt.store);
    p = resolve_sync_params(in, opt.params, opt.threads, exact, true);
    if (p.scope != SyncScope::All) throw UsageError("--stream on synchronises one set: --scope all");
    sum.key = sync_key(p);
    sum.F = p.F;
    const CycleLabels labels = read_cycle_labels(in);
    const std::size_t N = labels.subject.size();
    fitted = !pca_stored(in);
    if (!opt.force && !fitted && sync_group_serves(in, sum.key, how)) {  // reuse, as the stage graph does
      sum.reused = true;
      pca = read_pca(in);
      sum.medians = stored_medians(in, sum.key);
    } else {
      // The run's progress stages, opened together as the stage graph opens its own (the Python
      // package's watcher sees them all).
      const std::size_t pairs = N > 1 ? N * (N - 1) : 0;
      progress::Stage pca_stage("pca"), resample_stage("resample", N, "cycles"),
          median_stage(exact ? "all-pairs DSI" : "sampled median", exact ? pairs : 0, "pairs"),
          sync_stage("synchronise", N, "cycles");
      const WatchedStages watching(opt.hooks.watch, {&pca_stage, &resample_stage, &median_stage, &sync_stage});
      pca = fitted ? fit_streamed_pca(in, N) : read_pca(in);
      pca_stage.set_total(1);
      pca_stage.set_done(1);
      throw_if_cancelled(opt);
      const std::vector<hsize_t> shape{N, static_cast<hsize_t>(p.F), static_cast<hsize_t>(p.b)};
      auto resampled = std::make_shared<MatrixSpill>(shape, how.spill_dir, "the resampled set");
      auto synchronized = std::make_shared<MatrixSpill>(shape, how.spill_dir, "the synchronised set");
      const auto w = static_cast<std::size_t>(p.F) * static_cast<std::size_t>(p.b);
      RowMatrix X;  // exact: every row is read N times
      std::unique_ptr<FileSource> file;
      if (exact) X.resize(static_cast<Eigen::Index>(N), static_cast<Eigen::Index>(w));
      else file = std::make_unique<FileSource>(w, how.spill_dir);
      resample_streamed(in, pca, p, opt, *resampled, exact ? &X : nullptr, file.get(), resample_stage);
      throw_if_cancelled(opt);

      set.cycles.resize(N);
      std::iota(set.cycles.begin(), set.cycles.end(), std::int64_t{0});
      set.median_options = how.median;
      const AllPairsProgress progress = [&](std::size_t done, std::size_t total) {
        if (opt.hooks.cancelled()) throw Interrupted();  // a task boundary inside the pass
        median_stage.set_total(total);
        median_stage.set_done(done);
      };
      run_in_arena(opt.threads, [&] {
        if (exact) {
          median_streamed(set, X, p.F, p.b, p.dsi(), opt.threads, progress, how);
        } else {
          set.median_info = sampled_median(*file, p.F, p.b, p.dsi(), opt.threads, how.median, progress);
          set.median = set.median_info.median;
        }
      });
      throw_if_cancelled(opt);
      const MatrixSource memory(X);
      synchronize_streamed(exact ? static_cast<const CycleSource&>(memory) : *file, p, opt, set, *synchronized,
                           sync_stage);
      set.resampled_spill = std::move(resampled);
      set.synchronized_spill = std::move(synchronized);
      sum.medians.emplace_back("all", set.median);
      sum.pairs = set.median_info.pairs;
    }
    for (const auto& [name, row] : sum.medians) sum.median_names.push_back(cycle_name(labels, row));
  }
  sum.explained = pca.cumulative_explained();
  if (!sum.reused) {
    throw_if_cancelled(opt);  // nothing is written
    progress::Stage write("write " + opt.store);
    std::vector<std::pair<std::string, SyncedSet>> sets;
    sets.emplace_back("all", std::move(set));
    run_in_arena(opt.threads, [&] {  // the store's chunk filters use --threads threads
      StoreWriter w(opt.store, producer_string());
      if (fitted) write_pca(w, pca);
      write_sync_group(w, sum.key, p, sets);
      w.commit();
    });
  }
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace gaitflow
