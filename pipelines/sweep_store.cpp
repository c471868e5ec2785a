// Sweeps over several processes (MPI: ranks stage part files, rank 0 links them) and stored sweep tables
// (reading, the best row, CSV export).
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <optional>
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

namespace {

/// What a rank sends rank 0 when its tasks are done (text, numbers as %.17g, which round-trips):
/// "rank <interrupted> <tasks> <busy seconds>", "counts <computed/reused per stage>", one
/// "row <grid index> <accuracy> <mean class accuracy> <seconds> <tests> <computed>" per point it
/// finished and one "part <unit> <file>" per part file it staged.
std::string rank_report(const SweepSummary& mine, const std::vector<StagedPart>& parts, double busy) {
  std::string out;
  char buf[160];
  std::snprintf(buf, sizeof buf, "rank %d %zu %.17g\n", mine.interrupted ? 1 : 0, mine.tasks, busy);
  out += buf;
  out += "counts";
  for (std::size_t k = 0; k < kSweepStages; ++k)
    out += " " + std::to_string(mine.counts.computed[k]) + " " + std::to_string(mine.counts.reused[k]);
  out += "\n";
  for (std::size_t g = 0; g < mine.have.size(); ++g) {
    if (!mine.have[g]) continue;
    const SweepRow& r = mine.rows[g];
    std::snprintf(buf, sizeof buf, "row %zu %.17g %.17g %.17g %zu %d\n", g, r.accuracy, r.mean_class_accuracy,
                  r.seconds, r.tests, r.computed ? 1 : 0);
    out += buf;
  }
  for (const StagedPart& p : parts) out += "part " + p.unit + " " + p.file + "\n";
  return out;
}

}  // namespace

SweepSummary run_sweep_distributed(const SweepOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const int K = dist::size(), r = dist::rank();
  if (K == 1) return run_sweep(opt);
  const auto t0 = Clock::now();
  // 1. Rank 0 opens the store's one writer before any rank writes a part: its construction
  //    removes the parts no commit names (a killed run's), and its lock, held to the commit,
  //    keeps every other writer (and its clean-up) out until the ranks' parts are linked.
  std::optional<StoreWriter> w;
  if (r == 0) w.emplace(opt.store, producer_string());
  dist::barrier();
  // 2. Every rank draws tasks and stages its results as part files of the store.
  std::vector<StagedPart> parts;
  SweepOptions so = opt;
  if (r != 0) so.progress = nullptr;
  dist::WorkCounter counter;
  std::size_t drawn = 0;
  so.draw = [&] {
    const std::size_t t = counter.next();
    dist::set_work("sweep task " + std::to_string(t) + " (tasks " + std::to_string(++drawn) + " drawn by this rank)");
    return t;
  };
  so.staged = [&](const std::vector<StagedPart>& p) { parts.insert(parts.end(), p.begin(), p.end()); };
  const auto t_run = Clock::now();
  const SweepSummary mine = run_sweep(so);
  const double busy = std::chrono::duration<double>(Clock::now() - t_run).count();
  dist::fault_point("sweep");
  counter.close();
  dist::set_work("");
  // 3. Rank 0 gathers the rows and the parts' names (not the results: they are on disk).
  const std::size_t sent0 = dist::bytes_sent();
  const std::vector<std::string> reports = dist::gather_strings_to_root(rank_report(mine, parts, busy));
  dist::debug("sweep: " + std::to_string(mine.tasks) + " tasks (estimated " + std::to_string(mine.cost) + " s), " +
              std::to_string(std::count(mine.have.begin(), mine.have.end(), 1)) + " points, " +
              std::to_string(parts.size()) + " parts staged, busy " + std::to_string(busy) + " s; report " +
              std::to_string(r == 0 ? dist::bytes_received() : dist::bytes_sent() - sent0) + " bytes " +
              (r == 0 ? "received" : "sent") + ", " + std::to_string(dist::bytes_sent()) + " bytes sent in all");
  if (r != 0) {
    dist::barrier();  // rank 0 has committed
    return mine;
  }
  SweepSummary sum = mine;
  sum.counts = StageCounts{};
  bool interrupted = false;
  std::vector<StagedPart> all_parts;
  std::vector<std::size_t> others;  // points the other ranks finished
  for (int q = 0; q < K; ++q) {
    const std::string& text = reports[static_cast<std::size_t>(q)];
    for (std::size_t at = 0; at < text.size();) {
      const std::size_t end = text.find('\n', at);
      const std::vector<std::string> f = split(text.substr(at, end - at), ' ');
      at = end == std::string::npos ? text.size() : end + 1;
      if (f.empty()) continue;
      if (f[0] == "rank" && f.size() == 4) {
        interrupted = interrupted || f[1] == "1";
      } else if (f[0] == "counts" && f.size() == 1 + 2 * kSweepStages) {
        for (std::size_t k = 0; k < kSweepStages; ++k) {
          sum.counts.computed[k] += std::stoull(f[1 + 2 * k]);
          sum.counts.reused[k] += std::stoull(f[2 + 2 * k]);
        }
      } else if (f[0] == "row" && f.size() == 7) {
        const std::size_t g = std::stoull(f[1]);
        if (g >= sum.rows.size()) throw DataError("rank " + std::to_string(q) + " reported grid point " + f[1]);
        SweepRow& row = sum.rows[g];
        row.accuracy = std::stod(f[2]);
        row.mean_class_accuracy = std::stod(f[3]);
        row.seconds = std::stod(f[4]);
        row.tests = std::stoull(f[5]);
        row.computed = f[6] == "1";
        if (!sum.have[g]) others.push_back(g);
        sum.have[g] = 1;
      } else if (f[0] == "part" && f.size() == 3) {
        all_parts.push_back({f[1], f[2]});
      } else {
        throw DataError("rank " + std::to_string(q) + " sent an unreadable line to rank 0: " + f[0]);
      }
    }
  }
  // 4. One commit: the parts linked (or, for a single-file store, copied in), the table.
  for (const StagedPart& p : all_parts) w->link_staged(p);
  sum.finished = static_cast<std::size_t>(std::count(sum.have.begin(), sum.have.end(), 1));
  sum.interrupted = interrupted || sum.finished != sum.rows.size();
  if (!sum.interrupted) write_sweep_table(*w, opt, sum, std::chrono::duration<double>(Clock::now() - t0).count());
  w->commit();
  {  // a single-file store: the staged parts were copied in and removed; their directory goes too
    std::error_code ec;
    fs::remove(w->target_path() + ".parts", ec);  // (a store of parts: not empty, left alone)
  }
  if (opt.progress) {  // the other ranks' points, now committed
    std::size_t done = mine.finished;
    for (std::size_t g : others) {
      SweepProgress ev;
      ev.kind = SweepProgress::Kind::Point;
      ev.done = ++done;
      ev.total = sum.rows.size();
      ev.row = &sum.rows[g];
      ev.index = g;
      ev.counts = sum.counts;
      ev.elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
      ev.eta = 0;
      opt.progress(ev);
    }
  }
  sum.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  dist::barrier();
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
