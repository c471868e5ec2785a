#include "pipelines/export.hpp"

#include <filesystem>
#include <fstream>
#include <iomanip>

#include "engine/errors.hpp"
#include "engine/store.hpp"

namespace fs = std::filesystem;

namespace gaitflow {
namespace {

void export_dataset(const Store& s, const std::string& path, const fs::path& dir, std::vector<std::string>& out) {
  std::string name = path.substr(1);
  std::replace(name.begin(), name.end(), '/', '.');
  const fs::path file = dir / (name + ".csv");
  std::ofstream f(file);
  if (!f) throw DataError("cannot write " + file.string());
  f << std::setprecision(17);  // round-trips every double (the tidy tables write the shortest such text)
  const auto shape = s.shape(path);
  std::vector<std::string> strings;
  std::vector<double> values;
  bool is_string = false;
  try {
    values = s.read_f64(path).data;
  } catch (const StoreError&) {
    try {
      const auto v = s.read_i64(path).data;
      values.assign(v.begin(), v.end());
    } catch (const StoreError&) {
      strings = s.read_strings(path);
      is_string = true;
    }
  }
  const std::size_t cols = shape.size() >= 2 ? static_cast<std::size_t>(shape.back()) : 1;
  const std::size_t n = is_string ? strings.size() : values.size();
  const std::size_t lead = shape.size() > 2 ? shape.size() - 1 : 0;
  // header
  for (std::size_t k = 0; k < lead; ++k) f << "i" << k << ",";
  for (std::size_t c = 0; c < cols; ++c) {
    if (c) f << ",";
    if (shape.size() >= 2) f << "c" << c;
    else f << name;
  }
  f << "\n";
  for (std::size_t r = 0; r * cols < n; ++r) {
    if (lead) {
      std::size_t idx = r;
      std::vector<std::size_t> ii(lead);
      for (std::size_t k = lead; k-- > 0;) {
        ii[k] = idx % shape[k];
        idx /= shape[k];
      }
      for (auto v : ii) f << v << ",";
    }
    for (std::size_t c = 0; c < cols; ++c) {
      if (c) f << ",";
      if (is_string) f << '"' << strings[r * cols + c] << '"';
      else f << values[r * cols + c];
    }
    f << "\n";
  }
  out.push_back(file.string());
}

void walk(const Store& s, const std::string& path, const fs::path& dir, std::vector<std::string>& out) {
  if (s.is_dataset(path)) {
    export_dataset(s, path, dir, out);
    return;
  }
  for (const auto& c : s.list(path)) walk(s, path == "/" ? "/" + c : path + "/" + c, dir, out);
}

}  // namespace

std::string export_path(const Store& s, const std::string& what) {
  std::string path = what.empty() || what[0] != '/' ? "/" + what : what;
  while (path.size() > 1 && path.back() == '/') path.pop_back();
  if (!s.exists(path)) throw UsageError("--what " + what + ": " + s.path() + " has no " + path);
  return path;
}

std::vector<std::string> export_raw(const std::string& store, const std::string& what, const std::string& dir) {
  const Store s = Store::open_read(store);
  const std::string path = export_path(s, what);
  fs::create_directories(dir);
  std::vector<std::string> out;
  walk(s, path, dir, out);
  return out;
}

}  // namespace gaitflow
