// gaitflow._core: the compiled half of the Python package (docs/python.md). Array level here:
// trials, cycles, postures, DSI, all-pairs distances and the median, on numpy arrays, through the
// same engine functions as the CLI; the store commands are in bindings_store.cpp. The pure-Python
// layer (python/gaitflow/__init__.py) wraps these in documented functions and result objects.
#include "python/bindings.hpp"

#include "engine/config.hpp"
#include "engine/graph.hpp"
#include "gaitflow/version.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/body_model.hpp"
#include "nodes/cycles.hpp"
#include "nodes/dsi.hpp"
#include "nodes/postures.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/sync.hpp"

namespace gaitflow::python {

Joints joints_from_numpy(const DoubleArray& a, double fps) {
  require_ndim(a, 3, "joints");
  if (a.shape(1) != kJoints || a.shape(2) != 3)
    throw UsageError("joints: expected shape (T, 15, 3) (frames, joints of docs/method.md §1, x y z in metres), got (" +
                     std::to_string(a.shape(0)) + ", " + std::to_string(a.shape(1)) + ", " +
                     std::to_string(a.shape(2)) + ")");
  if (!plausible_fps(fps)) throw UsageError("fps: " + fps_out_of_range(fps));
  Joints j;
  j.xyz = to_matrix(a, static_cast<Eigen::Index>(a.shape(0)), 3 * kJoints);
  j.fps = fps;
  return j;
}

namespace {

py::array_t<double> joints_to_numpy(const Joints& j) {
  return to_numpy(j.xyz, {static_cast<py::ssize_t>(j.frames()), kJoints, 3});
}

/// Sets the gaitflow exception of `cls_name` (python/gaitflow/_errors.py) with the engine's message.
void set_error(const char* cls_name, const Error& e, const std::string& file = "", const std::string& where = "") {
  py::object cls = py::module_::import("gaitflow._errors").attr(cls_name);
  py::object exc = cls(e.what());
  exc.attr("exit_code") = e.exit_code();
  if (!file.empty() || !where.empty()) {
    exc.attr("file") = file;
    exc.attr("where") = where;
  }
  PyErr_SetObject(cls.ptr(), exc.ptr());
}

void translate(std::exception_ptr p) {
  try {
    if (p) std::rethrow_exception(p);
  } catch (const Interrupted&) {
    PyErr_SetNone(PyExc_KeyboardInterrupt);
  } catch (const InputError& e) {
    set_error("InputError", e, e.file(), e.where());
  } catch (const UsageError& e) {
    set_error("UsageError", e);
  } catch (const DataError& e) {
    set_error("DataError", e);
  } catch (const StoreError& e) {
    set_error("StoreError", e);
  } catch (const Error& e) {
    set_error("Error", e);
  }
}

/// TrialSpec of a file: format from the extension (or `format`), AMC's ASF beside it unless given.
TrialSpec spec_of(const std::string& path, const std::string& asf, const std::string& format) {
  TrialSpec spec = trial_from_path(path, parse_enum(kFormatNames, format, "format"));
  if (!asf.empty()) {
    if (spec.format != Format::Amc) throw UsageError("asf= is for AMC files only (" + path + " is " +
                                                     format_name(spec.format) + ")");
    spec.skeleton = asf;
  }
  return spec;
}

py::dict read_trial(const std::string& path, const std::string& asf, const std::string& format) {
  TrialSpec spec;
  Joints j;
  {
    py::gil_scoped_release nogil;
    spec = spec_of(path, asf, format);
    j = load_joints(spec);
  }
  py::dict d;
  d["joints"] = joints_to_numpy(j);
  d["fps"] = j.fps;
  d["subject"] = spec.subject;
  d["trial"] = spec.id;
  d["format"] = format_name(spec.format);
  d["path"] = spec.path;
  d["skeleton"] = spec.skeleton;
  return d;
}

py::dict split_trial(const DoubleArray& joints, double fps, const std::string& trial, int subject,
                     const std::string& path, const std::string& frame) {
  TrialResult r;
  r.spec.id = trial;
  r.spec.subject = subject;
  r.spec.path = path;
  r.joints = joints_from_numpy(joints, fps);
  const PostureFrame pf = parse_enum(kPostureFrameNames, frame, "frame");
  CycleDetection det;
  {
    py::gil_scoped_release nogil;
    split_cycles(r, pf);  // ingest's rule: what /cycles holds for this trial
    det = detect_cycles(r.joints);
  }
  std::vector<std::int64_t> start, stop, dstart, dstop;
  std::vector<std::string> reason;
  for (const Cycle& c : r.cycles) {
    start.push_back(c.start);
    stop.push_back(c.stop);
  }
  for (const DiscardedCycle& c : r.discarded) {
    dstart.push_back(c.start);
    dstop.push_back(c.stop);
    reason.push_back(c.reason);
  }
  py::dict d;
  d["start"] = to_numpy(start);
  d["stop"] = to_numpy(stop);
  d["discarded_start"] = to_numpy(dstart);
  d["discarded_stop"] = to_numpy(dstop);
  d["discarded_reason"] = reason;
  d["angle"] = to_numpy(det.angle);
  d["left_behind"] = to_numpy(det.left_behind);
  d["right_behind"] = to_numpy(det.right_behind);
  return d;
}

py::array_t<double> postures(const DoubleArray& joints, const std::string& frame) {
  const Joints j = joints_from_numpy(joints, 120.0);
  if (j.frames() < 1) throw UsageError("joints: no frames");
  Eigen::Matrix3d axes = world_frame();
  if (parse_enum(kPostureFrameNames, frame, "frame") == PostureFrame::Heading &&
      !heading_frame(j, 0, j.frames() - 1, axes))
    throw DataError("postures: no forward displacement from the first to the last frame (no heading frame; use "
                    "frame='world')");
  return to_numpy(compute_postures(j, 0, j.frames() - 1, axes));
}

DsiParams dsi_params(int D, double mu, const std::string& boundary, const std::string& precision) {
  DsiParams p;
  p.D = D;
  p.mu = mu;
  p.boundary = parse_enum(kBoundaryNames, boundary, "boundary");
  p.precision = parse_enum(kPrecisionNames, precision, "precision");
  return p;
}

py::tuple dsi(const DoubleArray& xn, const DoubleArray& xm, int D, double mu, const std::string& boundary) {
  require_ndim(xn, 2, "xn (F, b)");
  require_ndim(xm, 2, "xm (F, b)");
  if (xn.shape(0) != xm.shape(0) || xn.shape(1) != xm.shape(1))
    throw UsageError("xn and xm differ in shape: (" + std::to_string(xn.shape(0)) + ", " + std::to_string(xn.shape(1)) +
                     ") and (" + std::to_string(xm.shape(0)) + ", " + std::to_string(xm.shape(1)) + ")");
  const int F = static_cast<int>(xn.shape(0)), b = static_cast<int>(xn.shape(1));
  const DsiParams p = dsi_params(D, mu, boundary, "double");
  validate(p, F, b);
  std::vector<int> path;
  const double d = dsi_path(xn.data(), xm.data(), F, b, p, path);
  return py::make_tuple(d, to_numpy(path));
}

py::array_t<double> all_pairs(const DoubleArray& X, int D, double mu, const std::string& boundary,
                              const std::string& precision, int threads, const py::object& progress) {
  require_ndim(X, 3, "X (N cycles, F samples, b dimensions)");
  const auto N = static_cast<Eigen::Index>(X.shape(0));
  const int F = static_cast<int>(X.shape(1)), b = static_cast<int>(X.shape(2));
  if (N < 1) throw UsageError("X: no cycles (N = 0)");
  const DsiParams p = dsi_params(D, mu, boundary, precision);
  validate(p, F, b);
  check_threads(threads);
  const RowMatrix x = to_matrix(X, N, static_cast<Eigen::Index>(F) * b);
  const RowMatrix out = run_interruptible(
      [&](const std::atomic<bool>& cancel, Watch& w) {
        w.set_counter("all-pairs DSI", all_pairs_share_pairs(static_cast<int>(N), {}), "pairs");
        return all_pairs_distance(x, F, b, p, threads, [&](std::size_t done, std::size_t) {
          if (cancel.load()) throw Interrupted();  // a block boundary: the graph is cancelled
          w.set_done(done);
        });
      },
      progress);
  return to_numpy(out);
}

std::int64_t median(const DoubleArray& distance) {
  require_ndim(distance, 2, "distances (N, N)");
  if (distance.shape(0) != distance.shape(1) || distance.shape(0) < 1)
    throw UsageError("distances: expected a square (N, N) matrix, N >= 1, got (" + std::to_string(distance.shape(0)) +
                     ", " + std::to_string(distance.shape(1)) + ")");
  const auto N = static_cast<Eigen::Index>(distance.shape(0));
  return select_median(to_matrix(distance, N, N));
}

}  // namespace

}  // namespace gaitflow::python

PYBIND11_MODULE(_core, m) {
  using namespace gaitflow;
  using namespace gaitflow::python;
  m.doc() = "gaitflow's compiled engine (use the documented functions of the gaitflow package)";
  py::register_exception_translator(&translate);
  m.attr("version") = kVersion;
  m.attr("git_sha") = kGitSha;
  m.attr("producer") = producer_string();
  m.attr("paper_trials") = paper_trials();
  std::vector<std::string> joints;
  for (const auto& n : kJointNames) joints.emplace_back(n);
  m.attr("joint_names") = joints;
  m.attr("posture_columns") = posture_column_names();
  m.def("hardware_threads", &hardware_threads);
  m.def("resolve_data_dir", &resolve_data_dir, py::arg("value"));
  m.def("read_trial", &read_trial, py::arg("path"), py::arg("asf"), py::arg("format"));
  m.def("split_trial", &split_trial, py::arg("joints"), py::arg("fps"), py::arg("trial"), py::arg("subject"),
        py::arg("path"), py::arg("frame"));
  m.def("postures", &postures, py::arg("joints"), py::arg("frame"));
  m.def("dsi", &dsi, py::arg("xn"), py::arg("xm"), py::arg("D"), py::arg("mu"), py::arg("boundary"));
  m.def("all_pairs", &all_pairs, py::arg("X"), py::arg("D"), py::arg("mu"), py::arg("boundary"),
        py::arg("precision"), py::arg("threads"), py::arg("progress"));
  m.def("median", &median, py::arg("distances"));
  add_store_functions(m);
}
