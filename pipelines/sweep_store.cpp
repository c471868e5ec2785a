// Sweeps over several processes (MPI shards merged into the store) and stored sweep tables
// (reading, the best row, CSV export).
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cerrno>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "engine/config.hpp"
#include "engine/distributed.hpp"
#include "engine/errors.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "pipelines/detail/csv.hpp"
#include "pipelines/export.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/sweep.hpp"

namespace fs = std::filesystem;

namespace gaitflow {

using Clock = std::chrono::steady_clock;

SweepSummary run_sweep_distributed(const SweepOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const int K = dist::size(), r = dist::rank();
  if (K == 1) return run_sweep(opt);
  const auto t0 = Clock::now();
  if (opt.check_size) {  // once for the whole grid, on every rank (a rank that refuses ends them all)
    const SweepEstimate e = estimate_sweep(opt, K);
    if (r == 0) progress::note(describe_estimate(e));
    check_sweep_size(e, opt.yes);
  }
  // 1. This rank's points, on its own shard (a copy of the store: the stages it already holds
  //    are reused, the new ones stay in the shard).
  // Not <store>.tmp.<pid> itself: that is the temp file of rank 0's own writer of the store.
  const std::string shard = opt.store + ".tmp." + std::to_string(::getpid()) + ".shard";
  dist::remove_on_abort(shard);
  dist::remove_on_abort(shard + ".lock");
  // The root alone: a store of parts (schema_version 2) names them relative to its directory, so
  // the shard reads the store's parts in place and writes its new groups into <shard>.parts/.
  fs::copy_file(opt.store, shard, fs::copy_options::overwrite_existing);
  SweepOptions so = opt;
  so.check_size = false;
  so.store = shard;
  so.share_index = r;
  so.share_count = K;
  if (r != 0) so.progress = nullptr;
  const std::size_t n = opt.grid.points();
  dist::set_work("sweep points " + std::to_string(static_cast<std::size_t>(r) * n / static_cast<std::size_t>(K)) +
                 ".." + std::to_string((static_cast<std::size_t>(r) + 1) * n / static_cast<std::size_t>(K)) +
                 " of the plan order of " + std::to_string(n) + ", shard " + shard);
  const SweepSummary mine = run_sweep(so);
  dist::fault_point("sweep");
  dist::set_work("");
  // 2. Gather the shards' names (pids), statuses and stage counts on rank 0.
  std::vector<double> info{static_cast<double>(::getpid()), mine.interrupted ? 1.0 : 0.0};
  for (std::size_t k = 0; k < kSweepStages; ++k) {
    info.push_back(static_cast<double>(mine.counts.computed[k]));
    info.push_back(static_cast<double>(mine.counts.reused[k]));
  }
  const std::vector<double> all = dist::gather_to_root(info);
  SweepSummary sum;
  if (r == 0) {
    bool interrupted = false;
    StageCounts counts;
    StoreWriter w(opt.store, producer_string());
    for (int q = 0; q < K; ++q) {
      const double* v = all.data() + static_cast<std::size_t>(q) * info.size();
      interrupted = interrupted || v[1] != 0.0;
      for (std::size_t k = 0; k < kSweepStages; ++k) {
        counts.computed[k] += static_cast<std::size_t>(v[2 + 2 * k]);
        counts.reused[k] += static_cast<std::size_t>(v[3 + 2 * k]);
      }
      const std::string path = opt.store + ".tmp." + std::to_string(static_cast<long>(v[0])) + ".shard";
      const Store s = Store::open_read(path);
      if (s.exists("/pca") && !w.exists("/pca")) w.copy_from(s, "/pca");
      for (const char* top : {"/sync", "/models", "/identify"}) {
        if (!s.exists(top)) continue;
        for (const auto& name : s.list(top)) {
          const std::string g = std::string(top) + "/" + name;
          if (!w.exists(g)) w.copy_from(s, g);
        }
      }
    }
    w.commit();
    // 3. The whole grid on the store: every stage is there now, so this only writes the table.
    if (interrupted) {
      sum = mine;
      sum.interrupted = true;
    } else {
      SweepOptions whole = opt;
      whole.check_size = false;
      sum = run_sweep(whole);
    }
    sum.counts = counts;
    sum.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  } else {
    sum = mine;
  }
  dist::barrier();  // rank 0 has read every shard
  std::error_code ec;
  fs::remove(shard, ec);
  fs::remove(shard + ".lock", ec);
  fs::remove_all(shard + ".parts", ec);
  dist::remove_on_abort("");
  return sum;
}

// --- stored sweeps -----------------------------------------------------------------------------

std::vector<SweepTable> read_sweep_tables(const Store& st) {
  std::vector<SweepTable> out;
  if (!st.exists("/sweeps")) return out;
  for (const auto& key : st.list("/sweeps")) {
    const std::string g = "/sweeps/" + key;
    if (!st.exists(g + "/accuracy")) continue;
    SweepTable t;
    t.key = key;
    t.protocol = st.has_attr(g, "protocol") ? st.read_attr_string(g, "protocol") : "?";
    t.grid = st.has_attr(g, "grid") ? st.read_attr_string(g, "grid") : "";
    std::vector<std::string> cols;
    if (st.has_attr(g, "columns")) cols = split(st.read_attr_string(g, "columns"), ',');
    else cols = st.list(g);
    const std::size_t n = static_cast<std::size_t>(st.shape(g + "/accuracy")[0]);
    t.cells.assign(n, {});
    for (const auto& c : cols) {
      const std::string ds = g + "/" + c;
      if (!st.is_dataset(ds) || st.shape(ds).size() != 1 || st.shape(ds)[0] != n) continue;
      t.columns.push_back(c);
      std::vector<std::string> text(n);
      try {
        const auto v = st.read_f64(ds).data;
        for (std::size_t i = 0; i < n; ++i) text[i] = key_number(v[i]);
      } catch (const StoreError&) {
        try {
          const auto v = st.read_i64(ds).data;
          for (std::size_t i = 0; i < n; ++i) text[i] = std::to_string(v[i]);
        } catch (const StoreError&) {
          text = st.read_strings(ds);
        }
      }
      for (std::size_t i = 0; i < n; ++i) t.cells[i].push_back(text[i]);
    }
    t.accuracy = st.read_f64(g + "/accuracy").data;
    t.mean_class_accuracy = st.exists(g + "/mean_class_accuracy") ? st.read_f64(g + "/mean_class_accuracy").data
                                                                  : std::vector<double>(n, 0.0);
    out.push_back(std::move(t));
  }
  return out;
}

std::ptrdiff_t best_row(const SweepTable& t) {
  std::ptrdiff_t best = -1;
  for (std::size_t i = 0; i < t.accuracy.size(); ++i) {
    if (best < 0) {
      best = static_cast<std::ptrdiff_t>(i);
      continue;
    }
    const auto b = static_cast<std::size_t>(best);
    if (better_point(t.accuracy[i], t.mean_class_accuracy[i], t.accuracy[b], t.mean_class_accuracy[b]))
      best = static_cast<std::ptrdiff_t>(i);
  }
  return best;
}

std::string write_sweep_table(const Store& st, const SweepTable& t, const fs::path& file) {
  const std::vector<std::string> names = sweep_row_names(st, t);
  csv::Table f(file, [&] {
    std::vector<std::string> cols{"name"};
    cols.insert(cols.end(), t.columns.begin(), t.columns.end());
    return cols;
  }());
  for (std::size_t r = 0; r < t.cells.size(); ++r) {
    f.text(names[r]);
    for (const auto& cell : t.cells[r]) f.text(cell);  // numbers already as their shortest round-trip text
    f.row();
  }
  return f.close();
}

std::vector<std::string> export_sweep_csv(const std::string& store, const std::string& dir) {
  const Store st = Store::open_read(store);
  const auto tables = read_sweep_tables(st);
  if (tables.empty()) throw DataError(store + ": no stored sweeps (/sweeps)");
  fs::create_directories(dir);
  std::vector<std::string> files;
  for (const auto& t : tables) files.push_back(write_sweep_table(st, t, fs::path(dir) / ("sweep_" + t.key + ".csv")));
  return files;
}

}  // namespace gaitflow
