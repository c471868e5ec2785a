// Staged writers (store.hpp, StoreWriter::staged): the ranks of a distributed run write their
// results as part files of the store directly, and the one writer holding the store's lock links
// them into a new root and commits it. No result is copied or re-encoded on the way.
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"

namespace fs = std::filesystem;

namespace gaitflow {

using namespace detail;

StoreWriter StoreWriter::staged(const std::string& path, const std::string& producer) {
  return StoreWriter(path, producer, StagedTag{});
}

StoreWriter::StoreWriter(const std::string& path, const std::string& producer, StagedTag)
    : Store(Handle(), path), target_(resolve_target(path)) {
  (void)producer;  // the root is a copy of the store's; only its parts are kept
  silence_hdf5_errors();
  staged_ = true;
  parts_ = true;  // also beside a single-file store: the linking writer copies them in
  try {
    struct stat sb {};
    if (::stat(target_.c_str(), &sb) != 0) fail(path_, "", "no store to write parts for: " + describe_errno(errno));
    mode_ = sb.st_mode & 07777;
    keep_mode_ = true;
    // The root (for a single-file store: the whole file) as it is now: the groups the writes
    // read and the parents of the new links. Never committed.
    const int fd = create_temp(target_, path_, temp_);
    copy_into_and_close(target_, fd, temp_, path_);
    Handle fapl = file_access(true, Where{path_, "/"});
    file_ = checked(H5Fopen(temp_.c_str(), H5F_ACC_RDWR, fapl.get()), H5Fclose, Where{path_, ""},
                    "cannot open root copy for writing");
    check_schema();
  } catch (...) {
    abandon();
    throw;
  }
}

std::vector<StagedPart> StoreWriter::stage() {
  if (!staged_) fail(path_, "", "stage() is for staged writers (commit() commits this one)");
  if (committed_) fail(path_, "", "staged writer already staged");
  const hid_t f = file();
  std::vector<StagedPart> out;
  try {
    stamp_integrity();
    check(H5Fflush(f, H5F_SCOPE_GLOBAL), Where{path_, ""}, "cannot flush file");
    const std::string prefix = fs::path(target_).filename().string() + ".parts/";
    for (const auto& [unit, part] : fresh_) out.push_back({unit, prefix + fs::path(part.path).filename().string()});
    std::vector<SyncFile> files = close_parts();  // each part and the directory fsynced (together)
    sync_all(files, path_);
    committed_ = true;  // the parts are no longer this writer's to delete
    fresh_.clear();
    (void)file_.close();
    ::unlink(temp_.c_str());
  } catch (...) {
    abandon();
    throw;
  }
  return out;
}

void StoreWriter::link_staged(const StagedPart& p) {
  if (staged_) fail(path_, p.unit, "a staged writer cannot link parts");
  const hid_t f = file();
  const std::string unit = normalize(p.unit);
  const Where w{path_, unit};
  if (unit.empty() || part_unit(unit) != unit) fail(path_, unit, "is not a part's unit (cannot link " + p.file + ")");
  // Only a part of this store's own parts directory, named as a writer names them.
  const std::string prefix = fs::path(target_).filename().string() + ".parts/";
  const std::string name = p.file.rfind(prefix, 0) == 0 ? p.file.substr(prefix.size()) : "";
  if (name.empty() || name.find('/') != std::string::npos || name.size() < 4 ||
      name.compare(name.size() - 3, 3, ".h5") != 0)
    fail(path_, unit, "cannot link " + p.file + ": not a part file of this store");
  const fs::path dir = fs::path(target_).parent_path();
  const std::string file_path = ((dir.empty() ? fs::path(".") : dir) / p.file).string();
  if (!parts_) {  // a single-file store: the unit's groups copied in, the part file removed at commit
    if (exists(unit)) return;
    Handle fapl = file_access(false, w);
    Handle pf = checked(H5Fopen(file_path.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose, w, "cannot open staged part");
    const Store part(std::move(pf), file_path);
    copy_from(part, unit);
    return;
  }
  {
    // Present already (only another rank's part of the same deterministic result): keep it.
    bool present = true;
    const std::vector<std::string> c = components(unit);
    std::string parent;
    for (std::size_t i = 0; i + 1 < c.size() && present; ++i) {
      parent += "/" + c[i];
      present = H5Lexists(f, parent.c_str(), link_access()) > 0;
    }
    if (present && H5Lexists(f, unit.c_str(), link_access()) > 0) return;
  }
  if (!fs::is_regular_file(fs::symlink_status(file_path)))
    fail(path_, unit, "its staged part " + file_path + " is missing");
  create_parent_groups(f, unit, w);
  Handle lcpl = utf8_names(H5P_LINK_CREATE, w);
  check(H5Lcreate_external(p.file.c_str(), unit.c_str(), f, unit.c_str(), lcpl.get(), link_access()), w,
        "cannot link staged part");
}

}  // namespace gaitflow
