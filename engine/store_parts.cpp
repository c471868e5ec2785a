// The parts layout of a store (schema_version 2; docs/store.md, "Files on disk"): the store path
// is a small root file; each result group and each ingest group lives in its own immutable part
// file in `<store>.parts/`, named from the root by an HDF5 external link. A writer copies the root
// (not the store), writes its new groups into new parts, and commits by renaming the new root over
// the old one: a commit costs what it adds. Committed parts are never changed: a writer that
// changes a group copies its part first. Parts no commit references are deleted under the lock.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <set>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"

namespace fs = std::filesystem;

namespace gaitflow {
namespace detail {

namespace {
hid_t readonly_links(hid_t cls) {
  const hid_t p = H5Pcreate(cls);
  if (p < 0 || H5Pset_elink_acc_flags(p, H5F_ACC_RDONLY) < 0) throw StoreError("cannot create an HDF5 access list");
  return p;
}

/// The families whose members are each their own part.
constexpr const char* kFamilies[] = {"sync", "models", "identify", "sweeps", "analysis", "angles", "openset"};
bool is_family(const std::string& name) {
  return std::any_of(std::begin(kFamilies), std::end(kFamilies), [&](const char* f) { return name == f; });
}

/// 64-bit FNV-1a of a string, as 16 hex digits.
std::string fnv_hex(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

/// "<top>-<16 hex of the unit>-<generation>.h5": deterministic (the same commits give the same
/// names, so the same content gives the same files), and unlike any name a user would give.
std::string part_name(const std::string& unit, int generation) {
  const std::vector<std::string> c = components(unit);
  return (c.empty() ? std::string("root") : c[0]) + "-" + fnv_hex(unit) + "-" + std::to_string(generation) + ".h5";
}

bool looks_like_part(const std::string& name) {
  // <top>-<16 hex>-<digits>.h5
  if (name.size() < 4 || name.compare(name.size() - 3, 3, ".h5") != 0) return false;
  const std::string stem = name.substr(0, name.size() - 3);
  const std::size_t dash2 = stem.find_last_of('-');
  if (dash2 == std::string::npos || dash2 + 1 >= stem.size()) return false;
  if (stem.find_first_not_of("0123456789", dash2 + 1) != std::string::npos) return false;
  if (dash2 < 17 || stem[dash2 - 17] != '-') return false;
  return stem.substr(dash2 - 16, 16).find_first_not_of("0123456789abcdef") == std::string::npos;
}

std::string dir_of(const std::string& path) {
  const fs::path d = fs::path(path).parent_path();
  return d.empty() ? std::string(".") : d.string();
}
}  // namespace

hid_t link_access() {
  static const hid_t p = readonly_links(H5P_LINK_ACCESS);
  return p;
}
hid_t dataset_access() {
  static const hid_t p = readonly_links(H5P_DATASET_ACCESS);
  return p;
}
hid_t dataset_read_access() {
  static const hid_t p = [] {
    const hid_t l = readonly_links(H5P_DATASET_ACCESS);
    if (H5Pset_chunk_cache(l, H5D_CHUNK_CACHE_NSLOTS_DEFAULT, 0, H5D_CHUNK_CACHE_W0_DEFAULT) < 0)
      throw StoreError("cannot create an HDF5 access list");
    return l;
  }();
  return p;
}
hid_t group_access() {
  static const hid_t p = readonly_links(H5P_GROUP_ACCESS);
  return p;
}

void create_parent_groups(hid_t f, const std::string& unit, const Where& w) {
  const std::vector<std::string> c = components(unit);
  std::string parent;
  for (std::size_t i = 0; i + 1 < c.size(); ++i) {
    parent += "/" + c[i];
    if (H5Lexists(f, parent.c_str(), link_access()) > 0) continue;
    Handle gcpl = untimed_creation(H5P_GROUP_CREATE, w);
    Handle lcpl = utf8_names(H5P_LINK_CREATE, w);
    Handle g = checked(H5Gcreate2(f, parent.c_str(), lcpl.get(), gcpl.get(), group_access()), H5Gclose, w,
                       "cannot create group");
    check(g.close(), w, "cannot close group");
  }
}

std::string part_unit(const std::string& obj) {
  const std::vector<std::string> c = components(obj);
  if (c.empty()) return "";
  if (is_family(c[0])) return c.size() >= 2 ? "/" + c[0] + "/" + c[1] : "";
  return "/" + c[0];
}

std::string parts_dir(const std::string& target) { return target + ".parts"; }

std::vector<PartLink> part_links(hid_t root, const std::string& display) {
  std::vector<PartLink> out;
  const auto visit = [&](const std::string& group, auto& self, int depth) -> void {
    const Where w{display, group};
    Handle g = checked(H5Gopen2(root, group.c_str(), group_access()), H5Gclose, w, "cannot open group");
    for (const GroupLink& link : group_links(g.get(), w)) {
      const std::string& name = link.name;
      const std::string where = (group == "/" ? "" : group) + "/" + name;
      const H5L_info_t& li = link.info;
      if (li.type == H5L_TYPE_EXTERNAL) {
        std::vector<char> buf(li.u.val_size);
        check(H5Lget_val(g.get(), name.c_str(), buf.data(), buf.size(), link_access()), Where{display, where},
              "cannot read external link");
        const char* file = nullptr;
        const char* obj = nullptr;
        unsigned flags = 0;
        check(H5Lunpack_elink_val(buf.data(), buf.size(), &flags, &file, &obj), Where{display, where},
              "cannot read external link");
        out.push_back({where, file, obj});
      } else if (li.type == H5L_TYPE_HARD && depth == 0 && is_family(name)) {
        self(where, self, 1);
      }
    }
  };
  visit("/", visit, 0);
  return out;
}

std::size_t remove_unreferenced_parts(const std::string& target, const std::vector<PartLink>& keep) {
  const std::string dir = parts_dir(target);
  const std::string prefix = fs::path(dir).filename().string() + "/";
  std::set<std::string> kept;
  for (const PartLink& l : keep)
    if (l.file.rfind(prefix, 0) == 0) kept.insert(l.file.substr(prefix.size()));
  std::size_t n = 0;
  std::error_code ec;
  if (!fs::is_directory(fs::symlink_status(dir, ec))) return 0;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (!looks_like_part(name) || kept.count(name) != 0) continue;
    std::error_code rm;
    if (fs::remove(e.path(), rm)) ++n;
  }
  return n;
}

void check_parts_present(hid_t root, const std::string& root_path, const std::string& display) {
  const std::string dir = dir_of(root_path);
  for (const PartLink& l : part_links(root, display)) {
    std::error_code ec;
    // Only parts below the root's own directory: a link elsewhere (absolute, or through "..") is
    // not one gaitflow writes, and HDF5 would open whatever file it names.
    const fs::path rel(l.file);
    if (rel.is_absolute() || std::any_of(rel.begin(), rel.end(), [](const fs::path& c) { return c == ".."; }))
      fail(display, l.where, "links to " + l.file + ", outside the store's directory (not a gaitflow part)");
    const fs::path p = fs::path(dir) / l.file;
    if (!fs::is_regular_file(fs::symlink_status(p, ec)))
      fail(display, l.where,
           "its part file " + p.string() + " is missing (a store is its root file and its parts directory: copy "
           "both, e.g. with `gaitflow pack`)");
  }
}

}  // namespace detail

using namespace detail;

// ---------------------------------------------------------------------------------------------
// StoreWriter: parts

void StoreWriter::prepare(const std::string& obj, bool group) {
  if (!parts_) return;
  const std::string unit = part_unit(obj);
  if (unit.empty() || fresh_.count(unit) != 0) return;
  const bool at_unit = normalize(obj) == unit;
  const hid_t f = file();
  // The link itself (not what it names): H5Lexists on the unit's parent chain.
  const std::vector<std::string> c = components(unit);
  std::string parent;
  bool present = true;
  for (std::size_t i = 0; i + 1 < c.size() && present; ++i) {
    parent += "/" + c[i];
    present = H5Lexists(f, parent.c_str(), link_access()) > 0;
  }
  present = present && H5Lexists(f, unit.c_str(), link_access()) > 0;
  if (!present) {
    if (!at_unit || group) make_part(unit, "");
    return;
  }
  H5L_info_t li;
  check(H5Lget_info(f, unit.c_str(), &li, link_access()), Where{path_, unit}, "cannot read link");
  if (li.type != H5L_TYPE_EXTERNAL) return;  // a group kept in the root itself: written there
  for (const PartLink& l : part_links(f, path_))
    if (l.where == unit) {
      const fs::path from = fs::path(l.file).is_absolute() ? fs::path(l.file) : fs::path(target_).parent_path() / l.file;
      make_part(unit, from.string());
      return;
    }
  fail(path_, unit, "cannot find the part this link names");
}

hid_t StoreWriter::file_of(const std::string& obj) const {
  if (parts_ && !fresh_.empty()) {
    const auto it = fresh_.find(part_unit(obj));
    if (it != fresh_.end()) return it->second.file.get();
  }
  return file();
}

void StoreWriter::make_part(const std::string& unit, const std::string& from) {
  const hid_t f = file();
  const Where w{path_, unit};
  const std::string dir = parts_dir(target_);
  std::error_code ec;
  const fs::file_status ds = fs::symlink_status(dir, ec);
  if (fs::is_symlink(ds)) fail(path_, "", dir + " is a symbolic link (refusing to follow it)");
  if (!fs::exists(ds) && ::mkdir(dir.c_str(), 0777) != 0 && errno != EEXIST)
    fail(path_, "", "cannot create " + dir + ": " + describe_errno(errno));
  // The first free generation: committed parts and other units' parts are never reused.
  std::string name, path;
  int fd = -1;
  for (int gen = 1; gen < 1000000 && fd < 0; ++gen) {
    name = part_name(unit, gen);
    path = dir + "/" + name;
    fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
    if (fd < 0 && errno != EEXIST) fail(path_, unit, "cannot create " + path + ": " + describe_errno(errno));
  }
  if (fd < 0) fail(path_, unit, "cannot create a part file in " + dir);
  Part part{path, Handle()};
  try {
    Handle fapl = file_access(true, w);
    if (!from.empty()) {
      copy_into_and_close(from, fd, path, path_);
      part.file = checked(H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl.get()), H5Fclose, w, "cannot open part copy");
    } else {
      ::close(fd);
      Handle fcpl = untimed_creation(H5P_FILE_CREATE, w);
      part.file = checked(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose, w,
                          "cannot create part file");
      // The unit's own path inside its part, so that a part read alone says what it holds.
      std::string prefix;
      for (const std::string& c : components(unit)) {
        prefix += "/" + c;
        Handle gcpl = untimed_creation(H5P_GROUP_CREATE, w);
        Handle lcpl = utf8_names(H5P_LINK_CREATE, w);
        Handle g = checked(H5Gcreate2(part.file.get(), prefix.c_str(), lcpl.get(), gcpl.get(), H5P_DEFAULT), H5Gclose,
                           w, "cannot create group in part");
        check(g.close(), w, "cannot close group");
      }
    }
    // The root: the unit's parent groups (kept in the root), and the link, replacing the old one.
    create_parent_groups(f, unit, w);
    if (H5Lexists(f, unit.c_str(), link_access()) > 0)
      check(H5Ldelete(f, unit.c_str(), link_access()), w, "cannot replace link");
    Handle lcpl = utf8_names(H5P_LINK_CREATE, w);
    const std::string text = fs::path(target_).filename().string() + ".parts/" + name;
    check(H5Lcreate_external(text.c_str(), unit.c_str(), f, unit.c_str(), lcpl.get(), link_access()), w,
          "cannot link part");
  } catch (...) {
    (void)part.file.close();
    ::unlink(path.c_str());
    throw;
  }
  fresh_.emplace(unit, std::move(part));
}

void StoreWriter::drop_part(const std::string& unit) noexcept {
  const auto it = fresh_.find(unit);
  if (it == fresh_.end()) return;
  (void)it->second.file.close();
  ::unlink(it->second.path.c_str());
  fresh_.erase(it);
}

void StoreWriter::copy_contents(const Store& src) {
  const std::string root = "/";
  for (const std::string& a : src.list_attrs(root)) {
    if (a == "schema_version") continue;
    const Handle at = checked(H5Aopen_by_name(src.file(), "/", a.c_str(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
                              Where{src.path(), root}, "cannot open attribute");
    const Handle t(H5Aget_type(at.get()), H5Tclose);
    const H5T_class_t cls = H5Tget_class(t.get());
    if (cls == H5T_STRING) set_attr(root, a, src.read_attr_string(root, a));
    else if (cls == H5T_FLOAT) set_attr(root, a, src.read_attr_double(root, a));
    else if (cls == H5T_INTEGER) set_attr(root, a, src.read_attr_i64(root, a));
  }
  for (const std::string& name : src.list(root)) copy_from(src, "/" + name);
}

void StoreWriter::migrate_single_file() { copy_contents(Store::open_read(target_)); }

std::vector<SyncFile> StoreWriter::close_parts() {
  // Every part closed and given the store's mode; the caller fsyncs them (and the parts
  // directory, opened here too) before the root that names them replaces the store.
  const mode_t mode = keep_mode_ ? static_cast<mode_t>(mode_) : new_file_mode();
  std::vector<SyncFile> files;
  for (auto& [unit, part] : fresh_) {
    const Where w{path_, unit};
    check(H5Fflush(part.file.get(), H5F_SCOPE_LOCAL), w, "cannot flush part");
    if (part.file.close() < 0) fail_h5(path_, unit, "cannot close part " + part.path);
    const int fd = ::open(part.path.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC);
    if (fd < 0) fail(path_, unit, "cannot reopen " + part.path + ": " + std::strerror(errno));
    files.emplace_back(fd, unit, part.path);
    if (::fchmod(fd, mode) != 0) fail(path_, unit, "cannot set the mode of " + part.path + ": " + describe_errno(errno));
  }
  if (!fresh_.empty()) {
    const std::string dir = parts_dir(target_);
    const int fd = ::open(dir.c_str(), O_DIRECTORY | O_RDONLY | O_CLOEXEC);
    if (fd < 0) fail(path_, "", "cannot open " + dir + ": " + describe_errno(errno));
    files.emplace_back(fd, "", dir);
  }
  return files;
}

// ---------------------------------------------------------------------------------------------
// Copies

std::uintmax_t store_disk_bytes(const std::string& store) {
  namespace fs = std::filesystem;
  std::error_code ec;
  std::uintmax_t n = fs::file_size(store, ec);
  if (ec) n = 0;
  const fs::path parts = parts_dir(store);
  if (fs::is_directory(parts, ec))
    for (const auto& e : fs::recursive_directory_iterator(parts, ec))
      if (e.is_regular_file(ec)) n += e.file_size(ec);
  return n;
}

void copy_store(const std::string& from, const std::string& to) {
  const Store src = Store::open_read(from);
  const std::int64_t version = src.read_attr_i64("/", "schema_version");
  StoreWriter w(to, "copy", StoreWriter::Mode::Create, version >= 2 ? StoreWriter::Layout::Default
                                                                      : StoreWriter::Layout::Single);
  (void)w;
  // Byte copies: the root's links are renamed to the copy's parts directory.
  const std::string target = resolve_target(to);
  const std::string src_dir = fs::path(resolve_target(from)).parent_path().string();
  std::vector<PartLink> links;
  if (version >= 2) links = part_links(src.file(), src.path());
  const std::string dir = parts_dir(target);
  std::error_code ec;
  if (!links.empty()) fs::create_directories(dir, ec);
  for (const PartLink& l : links) {
    const fs::path p = fs::path(l.file).is_absolute() ? fs::path(l.file) : fs::path(src_dir.empty() ? "." : src_dir) / l.file;
    fs::copy_file(p, fs::path(dir) / p.filename(), fs::copy_options::overwrite_existing, ec);
    if (ec) fail(to, l.where, "cannot copy part " + p.string() + ": " + ec.message());
  }
  const std::string tmp = target + ".copy.tmp";
  fs::copy_file(resolve_target(from), tmp, fs::copy_options::overwrite_existing, ec);
  if (ec) fail(to, "", "cannot copy " + from + ": " + ec.message());
  {
    const std::string root = "/";
    Handle fapl = file_access(true, Where{to, root});
    Handle f = checked(H5Fopen(tmp.c_str(), H5F_ACC_RDWR, fapl.get()), H5Fclose, Where{to, ""}, "cannot open copy");
    for (const PartLink& l : links) {
      const Where lw{to, l.where};
      check(H5Ldelete(f.get(), l.where.c_str(), link_access()), lw, "cannot relink");
      const std::string text = fs::path(target).filename().string() + ".parts/" + fs::path(l.file).filename().string();
      Handle lcpl = utf8_names(H5P_LINK_CREATE, lw);
      check(H5Lcreate_external(text.c_str(), l.obj.c_str(), f.get(), l.where.c_str(), lcpl.get(), link_access()), lw,
            "cannot relink");
    }
    if (f.close() < 0) fail_h5(to, "", "cannot close copy");
  }
  if (::rename(tmp.c_str(), target.c_str()) != 0) fail(to, "", "cannot rename " + tmp + ": " + describe_errno(errno));
  // Parts of an earlier store at `to` that the copy does not name.
  const Store copy = Store::open_read(to);
  remove_unreferenced_parts(target, version >= 2 ? part_links(copy.file(), copy.path()) : std::vector<PartLink>{});
}

void pack_store(const std::string& from, const std::string& to, const std::string& producer) {
  const Store src = Store::open_read(from);
  StoreWriter w(to, producer, StoreWriter::Mode::Create, StoreWriter::Layout::Single);
  w.copy_contents(src);
  w.commit();
}

}  // namespace gaitflow
