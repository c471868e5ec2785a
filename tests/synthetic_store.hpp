#pragma once
// Writes a store holding only /cycles and /postures (what sync and identification need), from
// synthetic cycles, in the layout ingest writes.
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "engine/store.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow::test {

struct SyntheticCycle {
  std::int32_t subject = 0;
  std::string trial;
  RowMatrix postures;  ///< frames a..b: the cycle's frames, then its closing frame
};

inline void write_cycles_store(const std::string& path, const std::vector<SyntheticCycle>& cycles) {
  std::vector<std::int32_t> subject;
  std::vector<std::string> trial;
  std::vector<std::int64_t> start, stop, offsets{0};
  std::vector<double> data, closing;
  for (const auto& c : cycles) {
    const RowMatrix& p = c.postures;
    const auto n = p.rows() - 1;
    subject.push_back(c.subject);
    trial.push_back(c.trial);
    start.push_back(0);
    stop.push_back(n);
    data.insert(data.end(), p.data(), p.data() + n * kPostureDim);
    closing.insert(closing.end(), p.data() + n * kPostureDim, p.data() + (n + 1) * kPostureDim);
    offsets.push_back(offsets.back() + n);
  }
  StoreWriter w(path, producer_string(), StoreWriter::Mode::Create);
  w.write("/cycles/subject", subject);
  w.write("/cycles/trial", trial);
  w.write("/cycles/start", start);
  w.write("/cycles/stop", stop);
  w.write("/postures/data", data, {static_cast<hsize_t>(offsets.back()), static_cast<hsize_t>(kPostureDim)});
  w.write("/postures/offsets", offsets);
  w.write("/postures/closing", closing, {static_cast<hsize_t>(subject.size()), static_cast<hsize_t>(kPostureDim)});
  w.set_attr("/postures", "frame", "heading");
  w.commit();
}

/// `per_subject` noisy cycles of gait style styles[s] for subject 10+s (a sine pattern per
/// posture coordinate, shifted by the style); `cycles_per_trial` consecutive cycles share a trial.
inline void write_styled_store(const std::string& path, const std::vector<double>& styles, int per_subject,
                               double noise, unsigned seed, int cycles_per_trial) {
  constexpr double kTwoPi = 6.283185307179586476925;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::vector<SyntheticCycle> cycles;
  for (std::size_t s = 0; s < styles.size(); ++s)
    for (int c = 0; c < per_subject; ++c) {
      const int frames = 40 + static_cast<int>(rng() % 6);
      RowMatrix p(frames + 1, kPostureDim);
      for (int t = 0; t <= frames; ++t)
        for (int k = 0; k < kPostureDim; ++k) {
          const double ph = kTwoPi * t / frames;
          p(t, k) = std::sin(ph * (1 + k % 3) + 0.3 * k + styles[s] * (1 + 0.1 * k)) * (1 + 0.5 * styles[s] * (k % 2)) +
                    noise * nd(rng);
        }
      char buf[16];
      std::snprintf(buf, sizeof buf, "%02d_%02d", static_cast<int>(10 + s), c / cycles_per_trial + 1);
      cycles.push_back({static_cast<std::int32_t>(10 + s), buf, p});
    }
  write_cycles_store(path, cycles);
}

}  // namespace gaitflow::test
