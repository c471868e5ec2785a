// StoreWriter's lifetime (see store.hpp): the checks before a store is replaced, the lock, the
// temp file that starts as a copy of the store, commit (mode, fsync, atomic rename) and the one
// clean-up of every failure. What a writer writes is in store_write.cpp.
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"

namespace fs = std::filesystem;

namespace gaitflow {

using namespace detail;

// ---------------------------------------------------------------------------------------------
// StoreWriter: lifetime

namespace {
/// The root `schema` attribute of the HDF5 file at `path` ("" when it has none or is not
/// readable as a string); used to recognise a store before replacing it.
std::string root_schema(const std::string& path) {
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return "";
  Handle file(f, H5Fclose);
  if (H5Aexists_by_name(f, "/", "schema", H5P_DEFAULT) <= 0) return "";
  const hid_t a = H5Aopen_by_name(f, "/", "schema", H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) return "";
  Handle attr(a, H5Aclose);
  Handle type(H5Aget_type(a), H5Tclose);
  Handle space(H5Aget_space(a), H5Sclose);
  if (!type.valid() || !space.valid() || H5Tget_class(type.get()) != H5T_STRING ||
      H5Sget_simple_extent_npoints(space.get()) != 1) {
    return "";
  }
  try {
    const std::string root = "/";
    return read_string_data(a, true, type.get(), space.get(), 1, Where{path, root}).at(0);
  } catch (const StoreError&) {
    return "";
  }
}

/// The root attributes `schema` and `schema_version` of the HDF5 file at `path`: {"", 0} when
/// it has none or they are not readable.
std::pair<std::string, std::int64_t> root_schema_of(const std::string& path) {
  std::pair<std::string, std::int64_t> out{root_schema(path), 0};
  if (out.first.empty()) return out;
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return out;
  Handle file(f, H5Fclose);
  try {
    out.second = read_attr_number<std::int64_t>(f, path, "/", true, "schema_version", Want::I64);
  } catch (const StoreError&) {}
  return out;
}
}  // namespace

StoreWriter::StoreWriter(const std::string& path, const std::string& producer, Mode mode, Layout layout)
    : Store(Handle(), path), target_(resolve_target(path)) {
  silence_hdf5_errors();
  const std::string root = "/";
  const Where w{path_, root};
  // Refused before any file is touched (no lock file beside a directory or in a missing one).
  {
    std::error_code ec;
    const fs::file_status st = fs::status(target_, ec);
    if (fs::is_directory(st)) fail(path_, "", "is a directory, not a store");
    const fs::path dir = fs::path(target_).parent_path();
    if (!dir.empty() && !fs::is_directory(dir, ec)) fail(path_, "", "no such directory: " + dir.string());
  }
  // Testing hook (tests/test_integrity.cpp): widen the window between a command's reads and its
  // writer, so races with another process are reproducible. Not for production use.
  if (const char* d = std::getenv("GAITFLOW_TEST_WRITER_DELAY"); d != nullptr && *d != '\0') {
    const double seconds = std::strtod(d, nullptr);
    if (seconds > 0 && seconds < 60) ::usleep(static_cast<useconds_t>(seconds * 1e6));
  }
  claim_ = claim_temp(target_, path_);  // before `try`: a refused claim must not release another's
  try {
    // After the in-process claim (a second writer in this process is refused, not left waiting
    // on its own lock), before anything reads the target.
    lock_fd_ = lock_store(target_, path_);
    std::error_code ec;
    const fs::file_status st = fs::status(target_, ec);
    const bool existing = fs::exists(st);
    if (existing) {
      // Whatever the mode, only a gaitflow store is ever replaced.
      if (fs::is_directory(st)) fail(path_, "", "is a directory, not a store");
      const htri_t is_hdf5 = H5Fis_hdf5(target_.c_str());
      if (is_hdf5 < 0) fail_h5(path_, "", "cannot read file");
      if (is_hdf5 == 0) fail(path_, "", "exists but is not an HDF5 file (not overwriting it)");
      struct stat sb {};
      if (::stat(target_.c_str(), &sb) == 0) {
        mode_ = sb.st_mode & 07777;
        keep_mode_ = true;
      }
    }
    if (existing && mode != Mode::Update) {
      const auto [schema, version] = root_schema_of(target_);
      if (schema != kStoreSchema) fail(path_, "", "exists but is not a gaitflow store (not overwriting it)");
      if (version > kStoreSchemaVersion && mode != Mode::CreateReplacingNewer) {
        fail(path_, "",
             "exists and was written by a newer gaitflow (schema_version " + std::to_string(version) + " > " +
                 std::to_string(kStoreSchemaVersion) + "); not replacing it (ingest --force replaces it anyway)");
      }
    }
    // The layout: version 2 (root + parts) unless a single file is asked for. A version-1 store
    // stays one with GAITFLOW_STORE_LAYOUT=single, else its first update migrates it.
    const char* env = std::getenv("GAITFLOW_STORE_LAYOUT");
    const bool single_env = env != nullptr && std::string(env) == "single";
    const std::int64_t old_version = existing ? root_schema_of(target_).second : 0;
    const bool update = existing && mode == Mode::Update;
    const bool old_parts = existing && old_version > kStoreSingleFileVersion;
    if (layout == Layout::Single) {
      if (update && old_parts) fail(path_, "", "cannot update a store of parts as a single file (gaitflow pack makes one)");
      parts_ = false;
    } else {
      parts_ = (update && old_parts) || !single_env;
    }
    const bool migrate = update && parts_ && !old_parts;
    // Parts no committed root names (what writers killed before their commit left) go now, under
    // the lock; a new parts directory has none.
    // A newer store's parts are left alone (we cannot read its root), until a commit replaces it.
    if (parts_ && !(existing && old_version > kStoreSchemaVersion)) {
      std::vector<PartLink> keep;
      if (old_parts) {
        const Store current = Store::open_read(target_);
        keep = part_links(current.file(), current.path());
      }
      remove_unreferenced_parts(target_, keep);
    }
    const int fd = create_temp(target_, path_, temp_);
    if (update && !migrate) {
      // Start from a byte copy of the existing store, which must be one we can read.
      copy_into_and_close(target_, fd, temp_, path_);
      Handle fapl = file_access(true, w);
      file_ = checked(H5Fopen(temp_.c_str(), H5F_ACC_RDWR, fapl.get()), H5Fclose, Where{path_, ""},
                      "cannot open copy for writing");
      check_schema();
      // Under the lock: the store must still hold the ingested data this command read.
      if (scope_open()) check_pin(target_, path_, ingest_id());
    } else {
      ::close(fd);
      // New store, in the empty file just created. The file-creation list is also the root
      // group's creation list.
      Handle fapl = file_access(true, w);
      Handle fcpl = untimed_creation(H5P_FILE_CREATE, w);
      const std::string what = "cannot create " + temp_;
      file_ = checked(H5Fcreate(temp_.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose, Where{path_, ""},
                      what.c_str());
      set_attr("/", "schema", std::string(kStoreSchema));
      set_attr("/", "schema_version", parts_ ? kStoreSchemaVersion : kStoreSingleFileVersion);
      set_attr("/", "producer", producer);
      if (migrate) {
        migrate_single_file();  // the whole version-1 store, once, into parts
        set_attr("/", "schema_version", kStoreSchemaVersion);
        if (scope_open()) check_pin(target_, path_, ingest_id());
      }
    }
  } catch (...) {
    abandon();
    throw;
  }
}

StoreWriter::StoreWriter(StoreWriter&& o) noexcept
    : Store(static_cast<Store&&>(o)),
      target_(std::move(o.target_)),
      temp_(std::move(o.temp_)),
      claim_(std::move(o.claim_)),
      lock_fd_(o.lock_fd_),
      mode_(o.mode_),
      keep_mode_(o.keep_mode_),
      committed_(o.committed_),
      ingest_written_(o.ingest_written_),
      new_groups_(std::move(o.new_groups_)),
      parts_(o.parts_),
      fresh_(std::move(o.fresh_)),
      staged_(o.staged_) {
  o.temp_.clear();  // the moved-from writer no longer owns the file
  o.claim_.clear();
  o.lock_fd_ = -1;
  o.fresh_.clear();
}

StoreWriter::~StoreWriter() { abandon(); }

void StoreWriter::abandon() noexcept {
  (void)file_.close();
  if (!committed_) {  // this writer's parts: never named by a committed root
    while (!fresh_.empty()) drop_part(fresh_.begin()->first);
  }
  fresh_.clear();
  if (!temp_.empty() && !committed_) ::unlink(temp_.c_str());  // the target, if any, was never touched
  release_temp(claim_);
  unlock_store(lock_fd_);
}

void StoreWriter::commit() {
  if (committed_) fail(path_, "", "store already committed");
  if (staged_) fail(path_, "", "a staged writer does not commit (stage() ends it)");
  const hid_t f = file();
  try {
    stamp_integrity();
    const std::string ingest = ingest_written_ ? ingest_id() : "";
    const std::vector<PartLink> links = parts_ ? part_links(f, path_) : std::vector<PartLink>{};
    check(H5Fflush(f, H5F_SCOPE_GLOBAL), Where{path_, ""}, "cannot flush file");
    // The new parts, the parts directory and the new root reach the disk before the rename
    // replaces the store; their fsyncs run together (sync_all).
    std::vector<SyncFile> files;
    if (parts_) files = close_parts();
    // With the default (weak) close degree the file only really closes once nothing in it is
    // open. Every handle of this class is scoped to one call, so only the file itself is.
    if (H5Fget_obj_count(f, H5F_OBJ_ALL | H5F_OBJ_LOCAL) != 1) {
      fail(path_, "", "cannot commit: objects of the file are still open");
    }
    if (file_.close() < 0) fail_h5(path_, "", "cannot close file");
    // The temp file gets the replaced store's permissions (it was created 0600).
    const int fd = ::open(temp_.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC);
    if (fd < 0) fail(path_, "", "cannot reopen " + temp_ + ": " + std::strerror(errno));
    files.emplace_back(fd, "", temp_);
    if (::fchmod(fd, keep_mode_ ? static_cast<mode_t>(mode_) : new_file_mode()) != 0)
      fail(path_, "", "cannot set the mode of " + temp_ + ": " + std::strerror(errno));
    sync_all(files, path_);
    // Testing hook (tests/test_integrity.cpp): die between the parts and the root, the moment a
    // kill must leave the old store (and orphan parts) behind. Not for production use.
    if (const char* k = std::getenv("GAITFLOW_TEST_KILL_BEFORE_ROOT"); k != nullptr && *k == '1') ::raise(SIGKILL);
    if (::rename(temp_.c_str(), target_.c_str()) != 0) {  // atomic replacement on POSIX
      fail(path_, "", "cannot rename " + temp_ + " over " + target_ + ": " + describe_errno(errno));
    }
    committed_ = true;
    fresh_.clear();  // committed: named by the store now
    release_temp(claim_);
    if (ingest_written_) move_pin(target_, ingest);
    // Make the rename itself durable; best effort (not every file system syncs directories).
    const fs::path dir = fs::path(target_).parent_path();
    (void)sync_path(dir.empty() ? "." : dir.string(), true);
    // The parts the new root does not name (replaced or removed groups; the old store's, after
    // a Create), still under the lock.
    if (parts_ || std::filesystem::exists(parts_dir(target_))) remove_unreferenced_parts(target_, links);
    unlock_store(lock_fd_);
  } catch (...) {
    abandon();
    throw;
  }
}

}  // namespace gaitflow
