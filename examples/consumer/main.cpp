// A graph of gaitflow's nodes in someone else's program: synthetic walking cycles (one shape,
// shifted in time and of different lengths) are resampled in parallel by a oneTBB flow graph,
// restored to input order by gaitflow's sequencer, then synchronised with the DSI node: every
// ordered pair's distance, the median cycle, each cycle warped onto it, an action model learnt
// from the warped set. With a path argument it writes the result as a gaitflow store and reads it
// back. Exit status 0 when every check holds.
#include <oneapi/tbb/flow_graph.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "engine/graph.hpp"
#include "engine/store.hpp"
#include "gaitflow/version.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/dsi.hpp"
#include "nodes/model.hpp"
#include "nodes/resample.hpp"
#include "pipelines/sync.hpp"

namespace flow = oneapi::tbb::flow;
using gaitflow::RowMatrix;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// One cycle of `n` frames plus the closing frame (n+1 rows) in b = 3 dimensions: a periodic
/// curve whose phase is shifted by `shift` of a period.
RowMatrix synthetic_cycle(int n, double shift) {
  RowMatrix y(n + 1, 3);
  for (int t = 0; t <= n; ++t) {
    const double p = 2 * kPi * (static_cast<double>(t) / n + shift);
    y(t, 0) = std::sin(p);
    y(t, 1) = 0.5 * std::cos(2 * p);
    y(t, 2) = 0.2 * std::sin(3 * p + 0.3);
  }
  return y;
}

int failures = 0;
void check(bool ok, const char* what) {
  std::printf("%s: %s\n", ok ? "ok" : "FAILED", what);
  if (!ok) ++failures;
}

}  // namespace

int main(int argc, char** argv) {
  std::printf("gaitflow %s (%s) as a library\n", gaitflow::kVersion, gaitflow::kGitSha);
  const int N = 8, F = 60, b = 3;
  std::vector<RowMatrix> cycles;
  for (int i = 0; i < N; ++i) cycles.push_back(synthetic_cycle(90 + 7 * i, 0.02 * (i % 4)));

  // Flow graph: source -> resample (parallel) -> sequencer (input order) -> collect (serial).
  RowMatrix X(N, F * b);
  gaitflow::run_in_arena(2, [&] {
    flow::graph g;
    int next = 0;
    flow::input_node<gaitflow::Indexed<RowMatrix>> source(g, [&](oneapi::tbb::flow_control& fc) {
      if (next >= N) {
        fc.stop();
        return gaitflow::Indexed<RowMatrix>{};
      }
      gaitflow::Indexed<RowMatrix> m{static_cast<std::size_t>(next),
                                     std::make_shared<const RowMatrix>(cycles[static_cast<std::size_t>(next)])};
      ++next;
      return m;
    });
    flow::function_node<gaitflow::Indexed<RowMatrix>, gaitflow::Indexed<RowMatrix>> resample(
        g, flow::unlimited, [&](const gaitflow::Indexed<RowMatrix>& m) {
          return gaitflow::Indexed<RowMatrix>{m.index,
                                              std::make_shared<const RowMatrix>(gaitflow::resample_cycle(*m.value, F))};
        });
    auto order = gaitflow::make_sequencer<RowMatrix>(g);
    flow::function_node<gaitflow::Indexed<RowMatrix>, flow::continue_msg> collect(
        g, flow::serial, [&](const gaitflow::Indexed<RowMatrix>& m) {
          X.row(static_cast<Eigen::Index>(m.index)) = Eigen::Map<const Eigen::RowVectorXd>(m.value->data(), F * b);
          return flow::continue_msg{};
        });
    flow::make_edge(source, resample);
    flow::make_edge(resample, order);
    flow::make_edge(order, collect);
    source.activate();
    g.wait_for_all();
  });
  check(X.allFinite(), "every cycle resampled to F = 60 frames");

  const gaitflow::DsiParams dsi{15, 0.01, gaitflow::Boundary::Cyclic};
  const RowMatrix D = gaitflow::all_pairs_distance(X, F, b, dsi, 2);
  check(D.rows() == N && D.cols() == N, "all-pairs DSI distance matrix is N x N");
  double diag = 0;
  for (int i = 0; i < N; ++i) diag += D(i, i);
  check(diag == 0, "D(n, n) = 0");
  check(D.minCoeff() >= 0, "distances are >= 0");

  std::vector<std::int64_t> rows(N);
  for (int i = 0; i < N; ++i) rows[static_cast<std::size_t>(i)] = i;
  const gaitflow::SyncedSet s = gaitflow::synchronize_set(X, rows, F, b, dsi, 2);
  check(s.median >= 0 && s.median < N, "a median cycle is chosen");
  // Cycles that differ only by a time shift line up once synchronised to the median.
  double before = 0, after = 0;
  for (int i = 0; i < N; ++i) {
    before += (X.row(i) - X.row(s.median)).squaredNorm();
    after += (s.synchronized.row(i) - s.synchronized.row(s.median)).squaredNorm();
  }
  std::printf("  median cycle %lld; spread before %.4f, after synchronisation %.4f\n", static_cast<long long>(s.median),
              before, after);
  check(after < 0.25 * before, "synchronisation removes most of the time shifts");

  const gaitflow::ActionModel m = gaitflow::learn_model(s.synchronized, F, b, gaitflow::ModelOptions{});
  check(m.mean.rows() == F && m.mean.cols() == b && m.n_cycles == N, "an action model of the warped set");

  if (argc > 1) {
    const std::string path = argv[1];
    {
      gaitflow::StoreWriter w(path, "gaitflow_consumer", gaitflow::StoreWriter::Mode::Create);
      w.write("/consumer/distance", D);
      w.write("/consumer/mean", m.mean);
      w.write_scalar("/consumer/median", s.median);
      w.commit();
    }
    const gaitflow::Store r = gaitflow::Store::open_read(path);
    check(r.read_matrix("/consumer/distance") == D, "the store round-trips the distance matrix");
    check(r.read_scalar_i64("/consumer/median") == s.median, "and the median");
  }
  std::printf("%s\n", failures ? "consumer: FAILED" : "consumer: all checks passed");
  return failures ? 1 : 0;
}
