#include "pipelines/augment.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <stdexcept>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "engine/store_spill.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/sync.hpp"

namespace gaitflow {

namespace {

constexpr double kPi = 3.14159265358979323846;

/// splitmix64: a small, fully specified generator (the standard library's distributions are
/// not specified bit for bit, so they are not used).
struct Rng {
  std::uint64_t state;
  std::uint64_t next() {
    std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }  // [0, 1)
  double normal() {                                                           // Box-Muller
    const double u = 1.0 - uniform(), v = uniform();
    return std::sqrt(-2.0 * std::log(u)) * std::cos(2 * kPi * v);
  }
};

/// The new length m of a cycle of n frames: the first draw of its generator.
int synthetic_length(Rng& rng, int n, double tempo) {
  const double s = 1.0 + tempo * (2 * rng.uniform() - 1);
  return std::max(3, static_cast<int>(std::lround(n * s)));
}

/// The seed of synthetic cycle i's generator.
std::uint64_t cycle_seed(std::uint64_t seed, std::size_t i) {
  Rng mix{seed ^ (0xD1B54A32D192ED03ull * (i + 1))};
  return mix.next();
}

}  // namespace

void AugmentOptions::validate() const {
  if (cycles < 1 || cycles > 10000000) throw UsageError("--cycles must be in 1..10000000");
  if (!(warp >= 0 && warp < 1)) throw UsageError("--warp must be in [0, 1)");
  if (!(tempo >= 0 && tempo < 0.5)) throw UsageError("--tempo must be in [0, 0.5)");
  if (!(noise >= 0 && std::isfinite(noise))) throw UsageError("--noise must be a number >= 0");
  if (out.empty()) throw UsageError("--out is required");
  std::error_code ec;
  if (std::filesystem::exists(out, ec) && std::filesystem::equivalent(store, out, ec))
    throw UsageError("--out must not be the input store");
}

RowMatrix augment_cycle(const RowMatrix& P, std::uint64_t cycle_seed, double warp, double tempo, double noise) {
  const int n = static_cast<int>(P.rows()) - 1;
  if (n < 2 || P.cols() != kPostureDim) throw DataError("augment: a cycle needs >= 2 frames of 36 values");
  Rng rng{cycle_seed};
  const int m = synthetic_length(rng, n, tempo);
  double a[3];
  for (double& ak : a) ak = warp / 3.0 * (2 * rng.uniform() - 1);
  double o[kPostureDim], h[kPostureDim], th[kPostureDim];
  for (int k = 0; k < kPostureDim; ++k) {
    o[k] = noise * rng.normal();
    h[k] = noise * rng.normal();
    th[k] = 2 * kPi * rng.uniform();
  }
  // Frame i of the periodic extension (frames 0..n exist; frame n closes the cycle).
  auto frame = [&](int i) {
    if (i < 0) i += n;
    else if (i > n) i -= n;
    return P.row(i);
  };
  RowMatrix out(m + 1, kPostureDim);
  for (int j = 0; j <= m; ++j) {
    const double u = static_cast<double>(j) / m;
    double phi = u;
    for (int k = 1; k <= 3; ++k) phi += a[k - 1] * std::sin(kPi * k * u) / (kPi * k);
    const double x = std::clamp(phi, 0.0, 1.0) * n;
    int i = std::min(static_cast<int>(std::floor(x)), n - 1);
    const double t = x - i, t2 = t * t, t3 = t2 * t;
    // Catmull-Rom through frames i-1, i, i+1, i+2.
    const double w0 = -0.5 * t3 + t2 - 0.5 * t, w1 = 1.5 * t3 - 2.5 * t2 + 1.0, w2 = -1.5 * t3 + 2.0 * t2 + 0.5 * t,
                 w3 = 0.5 * t3 - 0.5 * t2;
    out.row(j) = w0 * frame(i - 1) + w1 * frame(i) + w2 * frame(i + 1) + w3 * frame(i + 2);
    for (int k = 0; k < kPostureDim; ++k) out(j, k) += o[k] + h[k] * std::sin(2 * kPi * u + th[k]);
    for (int l = 0; l < kLimbs; ++l) {
      auto v = out.row(j).segment<3>(3 * l);
      const double norm = v.norm();
      if (!(norm > 1e-9)) throw DataError("augment: a limb vector vanished (noise too large?)");
      v /= norm;
    }
  }
  return out;
}

AugmentSummary run_augment(const AugmentOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const auto t0 = std::chrono::steady_clock::now();
  opt.validate();
  TrainingSet set;
  std::string frame = "heading", layout, data_dir;
  {
    const Store in = Store::open_read(opt.store);
    set = read_training_set(in);
    if (in.has_attr("/postures", "frame")) frame = in.read_attr_string("/postures", "frame");
    if (in.has_attr("/postures", "layout")) layout = in.read_attr_string("/postures", "layout");
    if (in.has_attr("/", "data_dir")) data_dir = in.read_attr_string("/", "data_dir");
  }
  const std::size_t N = opt.cycles, M = set.postures.size();
  std::vector<std::size_t> source(N);
  for (std::size_t i = 0; i < N; ++i) source[i] = i * M / N;  // N, M < 2^31: no overflow
  // Each cycle's length is the first draw of its generator: /postures/offsets and the shape of
  // /postures/data are known before any posture is made, so the postures go to the store in
  // bands as they are made (a MatrixSpill: the dataset write(data) would make, byte for byte),
  // never all in memory (issue 19: 100,000 cycles are 3.9 GB of them).
  std::vector<std::int64_t> offsets{0};
  offsets.reserve(N + 1);
  for (std::size_t i = 0; i < N; ++i) {
    Rng rng{cycle_seed(opt.seed, i)};
    offsets.push_back(offsets.back() +
                      synthetic_length(rng, static_cast<int>(set.postures[source[i]].rows()) - 1, opt.tempo));
  }
  const auto P = static_cast<hsize_t>(offsets.back());
  MatrixSpill data({P, static_cast<hsize_t>(kPostureDim)}, spill_dir_beside(opt.out), "the synthetic postures");
  RowMatrix closing(static_cast<Eigen::Index>(N), kPostureDim);
  SpillRows rows(data);
  // Cycles made at once (GAITFLOW_AUGMENT_CHUNK for tests): about 80 MB of postures.
  const std::size_t chunk = env_count("GAITFLOW_AUGMENT_CHUNK", 2048);
  progress::Stage stage("augment", N, "cycles");
  run_in_arena(opt.threads, [&] {
    const std::size_t in_flight = 4 * static_cast<std::size_t>(effective_threads(opt.threads));
    for (std::size_t c0 = 0; c0 < N; c0 += chunk) {
      std::vector<RowMatrix> cycles(std::min(N, c0 + chunk) - c0);
      graph_for_each(cycles.size(), in_flight, [&](std::size_t k) {
        const std::size_t i = c0 + k;
        cycles[k] = augment_cycle(set.postures[source[i]], cycle_seed(opt.seed, i), opt.warp, opt.tempo, opt.noise);
        stage.advance();
      });
      for (std::size_t k = 0; k < cycles.size(); ++k) {
        const RowMatrix& p = cycles[k];
        const auto n = p.rows() - 1;
        if (n != offsets[c0 + k + 1] - offsets[c0 + k]) throw std::logic_error("augment: a cycle's length changed");
        rows.append(p.data(), static_cast<std::size_t>(n));
        closing.row(static_cast<Eigen::Index>(c0 + k)) = p.row(n);
        RowMatrix().swap(cycles[k]);
      }
    }
    rows.finish();
  });

  AugmentSummary sum;
  std::vector<std::int32_t> subject;
  std::vector<std::string> trial;
  std::vector<std::int64_t> start, stop, src;
  std::vector<char> used(M, 0);
  for (std::size_t i = 0; i < N; ++i) {
    const int s = set.subject[source[i]];
    char name[32];
    std::snprintf(name, sizeof name, "aug_%02d_%06zu", s, i);
    subject.push_back(s);
    trial.emplace_back(name);
    start.push_back(0);
    stop.push_back(offsets[i + 1] - offsets[i]);
    src.push_back(static_cast<std::int64_t>(source[i]));
    sum.per_subject[s]++;
    used[source[i]] = 1;
  }
  StoreWriter w(opt.out, producer_string(), StoreWriter::Mode::Create);
  if (!data_dir.empty()) w.set_attr("/", "data_dir", data_dir);
  w.set_attr("/", "augmented_from", opt.store);
  w.create_group("/trials");  // synthetic cycles have no trial data (joints)
  w.set_attr("/trials", "description", "none: the cycles of this store are synthetic (see /augment)");
  w.write("/cycles/subject", subject);
  w.write("/cycles/trial", trial);
  w.write("/cycles/start", start);
  w.write("/cycles/stop", stop);
  w.set_attr("/cycles", "description",
             "synthetic walking cycles (gaitflow augment): frames [start, stop) of their own synthetic trial, "
             "stop closes the period");
  w.write("/cycles/discarded/trial", std::vector<std::string>{});
  w.write("/cycles/discarded/start", std::vector<std::int64_t>{});
  w.write("/cycles/discarded/stop", std::vector<std::int64_t>{});
  w.write("/cycles/discarded/reason", std::vector<std::string>{});
  w.write("/postures/data", data);
  w.write("/postures/offsets", offsets);
  w.write("/postures/closing", closing);
  w.set_attr("/postures", "frame", frame);
  if (!layout.empty()) w.set_attr("/postures", "layout", layout);
  w.write("/augment/source_cycle", src);
  w.set_attr("/augment", "description", "row of /cycles in the source store each synthetic cycle was made from");
  w.set_attr("/augment", "source", opt.store);
  w.set_attr("/augment", "seed", static_cast<std::int64_t>(opt.seed));
  w.set_attr("/augment", "warp", opt.warp);
  w.set_attr("/augment", "tempo", opt.tempo);
  w.set_attr("/augment", "noise", opt.noise);
  w.commit();
  sum.cycles = N;
  sum.postures = static_cast<std::size_t>(P);
  for (char u : used) sum.sources += u ? 1 : 0;
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace gaitflow
