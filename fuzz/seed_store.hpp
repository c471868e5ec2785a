#pragma once
// The fuzz_store seed that exercises every reader: small datasets of each element type, a
// scalar of each kind, a 3-D dataset and attributes on groups. Written with the real
// StoreWriter by fuzz_store (GAITFLOW_FUZZ_STORE_SEED) and rebuilt byte for byte by
// tests/test_fuzz_regressions.cpp, which replays a fuzzer finding on it.
#include <cstdint>
#include <string>
#include <vector>

#include "engine/store.hpp"

namespace gaitflow::fuzz {

inline void write_small_seed_store(const std::string& path) {
  StoreWriter w(path, "gaitflow fuzz seed", StoreWriter::Mode::Create);
  RowMatrix m(4, 3);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = 0.25 * static_cast<double>(i);
  w.write("/trials/07_01/joints", m);
  w.write("/trials/07_01/start", std::vector<std::int32_t>{0, 120, 241});
  w.write("/trials/07_01/frames", std::vector<std::int64_t>{316});
  w.write("/trials/names", std::vector<std::string>{"07_01", "07_02", ""});
  w.write_scalar("/model/k", std::int64_t{7});
  w.write_scalar("/model/sigma", 0.5);
  w.write("/model/cube", std::vector<double>(24, 1.5), {2, 3, 4});
  w.set_attr("/trials/07_01", "subject", "07");
  w.set_attr("/trials/07_01", "fps", 120.0);
  w.set_attr("/model", "n", std::int64_t{3});
  w.commit();
}

}  // namespace gaitflow::fuzz
