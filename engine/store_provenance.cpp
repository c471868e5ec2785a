// Provenance of a store's content (see store.hpp and docs/store.md, "Integrity"): the ingest id
// of the ingested data, ReadScope's pins that catch another process re-ingesting meanwhile, a
// result group's stale_reason, and the attributes a StoreWriter stamps at commit.
#include <algorithm>
#include <cstdio>
#include <map>
#include <mutex>
#include <set>

#include "engine/detail/store_internal.hpp"
#include "engine/store.hpp"

namespace gaitflow {

using namespace detail;

namespace {
/// ReadScope's state: how deep the open scopes nest, and each store's pinned ingest id.
struct Pins {
  std::mutex m;
  int depth = 0;
  std::map<std::string, std::string> ingest;  // store key -> ingest id
};
Pins& pins() {
  static Pins p;
  return p;
}
}  // namespace

namespace detail {

/// Whether a ReadScope is open (outside one, nothing is pinned or checked).
bool scope_open() {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  return p.depth > 0;
}

/// Inside a ReadScope: pins `id` for `target` on first sight, else throws StoreConflict when it
/// differs from the pinned one. Outside any scope: nothing.
void check_pin(const std::string& target, const std::string& display, const std::string& id) {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  if (p.depth == 0) return;
  const auto [it, fresh] = p.ingest.emplace(store_key(target), id);
  if (fresh || it->second == id) return;
  throw StoreConflict(display + ": another process replaced the store's ingested data while this command ran (" +
                      kIngestIdAttr + " " + (it->second.empty() ? "none" : it->second) + " when it was read, now " +
                      (id.empty() ? "none" : id) +
                      "); nothing computed from the old data was written by this command: run it again");
}

/// After a commit that wrote new ingested data: the scope's reads now expect it.
void move_pin(const std::string& target, const std::string& id) {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  if (p.depth > 0) p.ingest[store_key(target)] = id;
}

}  // namespace detail

namespace {
/// 64-bit FNV-1a, fed in pieces.
struct Fnv {
  std::uint64_t h = 1469598103934665603ull;
  void add(const void* data, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 1099511628211ull;
  }
  template <class T>
  void add_values(const std::vector<T>& v) {
    const std::uint64_t n = v.size();
    add(&n, sizeof n);
    add(v.data(), v.size() * sizeof(T));
  }
};
}  // namespace

ReadScope::ReadScope() {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  ++p.depth;
}

ReadScope::~ReadScope() {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  if (--p.depth == 0) p.ingest.clear();
}

std::string Store::compute_ingest_id() const {
  if (!exists("/cycles/subject")) return "";
  // Every dataset the derived results are computed from, each with its length, in fixed order
  // (a missing one counts as empty): two stores have the same id exactly when they hold the same
  // cycles and postures.
  Fnv h;
  const auto ints = [&](const char* obj) {
    h.add_values(exists(obj) ? read_i64(obj).data : std::vector<std::int64_t>{});
  };
  const auto reals = [&](const char* obj) {
    const std::vector<hsize_t> sh = exists(obj) ? shape(obj) : std::vector<hsize_t>{};
    if (sh.size() != 2) {
      h.add_values(exists(obj) ? read_f64(obj).data : std::vector<double>{});
      return;
    }
    // The same bytes as add_values(read_f64(obj).data), read in slices of 2^17 rows: the
    // postures of 100,000 cycles are 3.9 GB (issue 19).
    const std::uint64_t n = sh[0] * sh[1];
    h.add(&n, sizeof n);
    constexpr hsize_t kSlice = hsize_t{1} << 17;
    for (hsize_t r = 0; sh[1] > 0 && r < sh[0]; r += kSlice) {
      const RowMatrix m = read_matrix_rows(obj, r, std::min(kSlice, sh[0] - r));
      h.add(m.data(), static_cast<std::size_t>(m.size()) * sizeof(double));
    }
  };
  ints("/cycles/subject");
  for (const std::string& t : exists("/cycles/trial") ? read_strings("/cycles/trial") : std::vector<std::string>{}) {
    h.add(t.data(), t.size());
    h.add("", 1);
  }
  ints("/cycles/start");
  ints("/cycles/stop");
  ints("/postures/offsets");
  reals("/postures/data");
  reals("/postures/closing");
  const std::string frame =
      exists("/postures") && has_attr("/postures", "frame") ? read_attr_string("/postures", "frame") : "";
  h.add(frame.data(), frame.size());
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h.h));
  return hex;
}

std::string Store::stale_reason(const std::string& group) const {
  if (!has_attr(group, kIngestIdAttr)) return "provenance unknown: written before gaitflow recorded it";
  const std::string from = read_attr_string(group, kIngestIdAttr), now = ingest_id();
  if (from == now) return "";
  return "stale: computed from ingest_id " + from + ", the store holds " + (now.empty() ? "no cycles" : now);
}

std::string Store::ingest_id() const {
  if (has_attr("/", kIngestIdAttr)) return read_attr_string("/", kIngestIdAttr);
  return compute_ingest_id();
}

// ---------------------------------------------------------------------------------------------
// StoreWriter: what commit() stamps

namespace {
/// The result group an object belongs to ("/sync/<key>" for "/sync/<key>/median"; "/pca"), or
/// "" for objects outside the result collections.
std::string result_group_of(const std::vector<std::string>& parts) {
  if (parts.empty()) return "";
  if (parts[0] == "pca") return "/pca";
  static const std::set<std::string> collections{"sync", "models", "analysis", "angles", "identify", "sweeps",
                                                  "openset"};
  if (parts.size() >= 2 && collections.count(parts[0])) return "/" + parts[0] + "/" + parts[1];
  return "";
}
}  // namespace

void StoreWriter::note_write(const std::string& obj, bool prepare_unit) {
  if (prepare_unit) prepare(obj);
  const std::vector<std::string> parts = components(obj);
  if (!parts.empty() && (parts[0] == "cycles" || parts[0] == "postures")) ingest_written_ = true;
  const std::string g = result_group_of(parts);
  if (!g.empty() && std::find(new_groups_.begin(), new_groups_.end(), g) == new_groups_.end()) new_groups_.push_back(g);
}

void StoreWriter::stamp_integrity() {
  if (ingest_written_ || !has_attr("/", kIngestIdAttr)) {
    const std::string id = compute_ingest_id();
    if (!id.empty()) set_attr("/", kIngestIdAttr, id);
  }
  if (new_groups_.empty()) return;
  const std::string id = ingest_id();
  for (const std::string& g : new_groups_) {
    if (is_group(g)) set_attr(g, kIngestIdAttr, id);
  }
}

}  // namespace gaitflow
