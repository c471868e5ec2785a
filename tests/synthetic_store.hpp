#pragma once
// Writes a store holding only /cycles and /postures (what sync and identification need), from
// synthetic cycles, in the layout ingest writes.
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

}  // namespace gaitflow::test
