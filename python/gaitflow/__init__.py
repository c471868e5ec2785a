"""gaitflow from Python: gait analysis and identification on CMU motion capture.

The same engine as the ``gaitflow`` command line (one C++ library, oneTBB flow graphs), on numpy
arrays or on a gaitflow HDF5 store. See docs/python.md.

Array level (numpy in, numpy out, no store)::

    t = gaitflow.read_trial("35_01.amc")          # joints (T, 15, 3) metres, fps, subject, trial
    c = gaitflow.detect_cycles(t)                  # kept cycles and the discarded ones with reasons
    P = gaitflow.postures(t.joints[c.start[0]:c.stop[0] + 1])   # (T, 36) direction cosines
    d, path = gaitflow.dsi(xn, xm, D=20, mu=0.05)  # one pair: distance and disparity path
    Dm = gaitflow.all_pairs(X, D=20, mu=0.05)      # X (N, F, b) -> (N, N), as the CLI's sync
    gaitflow.median(Dm)                            # the CLI's median rule

Store level (through the CLI's planner; results are pandas DataFrames and numpy arrays)::

    st = gaitflow.Store("paper.h5")
    st.ingest(trials="paper")
    s = st.sync(b=10, mu=0.05, D=40)
    r = st.identify(protocol="fullcycle")
    r.confusion                                    # DataFrame, subjects as labels
    st.results()                                   # every stored result with its parameters

Errors are :class:`Error` subclasses carrying the CLI's category (:class:`UsageError`,
:class:`InputError`, :class:`DataError`, :class:`StoreError`); Ctrl-C raises KeyboardInterrupt.
"""

import numpy as _np

from . import _core
from ._errors import DataError, Error, InputError, StoreError, UsageError
from ._progress import Progress, run as _run

__version__ = _core.version
#: The CLI's ``--version`` text: "gaitflow <version> (<git sha>)".
producer = _core.producer
#: The paper's 67 training trials (method.md §1), "SS_TT".
paper_trials = list(_core.paper_trials)

#: The 15 joints of the body model (docs/method.md §1), in the order of ``joints``' second axis.
JOINTS = tuple(_core.joint_names)
#: The 36 posture columns: limb (method.md §1 order) and axis, "hip_x" ... "right_forearm_z".
POSTURE_COLUMNS = tuple(_core.posture_columns)

__all__ = ["read_trial", "detect_cycles", "postures", "dsi", "all_pairs", "median", "Trial", "Cycles",
           "Store", "Error", "UsageError", "InputError", "DataError", "StoreError", "Progress",
           "paper_trials", "producer", "JOINTS", "POSTURE_COLUMNS", "__version__"]


class Trial:
    """One motion-capture trial: ``joints`` (T, 15, 3) in metres (Y up), ``fps``, ``subject``
    (int, 0 when the file name is not SS_TT), ``trial`` (its id, e.g. "35_01"), ``format``
    ("amc", "bvh" or "c3d"), ``path`` and ``skeleton`` (the ASF of an AMC file)."""

    def __init__(self, joints, fps=120.0, subject=0, trial="", format="", path="", skeleton=""):
        self.joints = _np.asarray(joints, dtype=float)
        self.fps, self.subject, self.trial = float(fps), int(subject), str(trial)
        self.format, self.path, self.skeleton = format, path, skeleton

    @property
    def frames(self):
        return self.joints.shape[0]

    def __repr__(self):
        return "Trial(%r, %d frames at %g fps, subject %d, %s)" % (self.trial, self.frames, self.fps,
                                                                    self.subject, self.format)


def read_trial(path, asf=None, format="auto"):
    """Reads a motion file into a :class:`Trial` (no store).

    path: an .amc (its skeleton: ``asf=``, else SS.asf or the only .asf beside it, as the CLI
    finds it), .bvh or .c3d file. format: "auto" (from the extension), "amc", "bvh" or "c3d".
    Raises InputError for a malformed file (``file`` and ``where`` name the place), DataError
    when the file or its skeleton is missing.
    """
    d = _core.read_trial(str(path), "" if asf is None else str(asf), format)
    return Trial(d["joints"], d["fps"], d["subject"], d["trial"], d["format"], d["path"], d["skeleton"])


class Cycles:
    """The walking cycles of a trial (method.md §3), as ingest keeps them.

    ``start``, ``stop``: int arrays, frames [start, stop) of each kept cycle (``stop`` closes the
    period); ``table``: the same as a DataFrame (trial, cycle, start, stop, frames);
    ``discarded``: DataFrame (trial, start, stop, reason); ``angle``: the smoothed leg angle per
    frame (radians); ``left_behind``, ``right_behind``: the accepted maxima.
    """

    def __init__(self, trial, d):
        import pandas as pd
        self.trial = trial
        self.start, self.stop = d["start"], d["stop"]
        self.angle, self.left_behind, self.right_behind = d["angle"], d["left_behind"], d["right_behind"]
        self.table = pd.DataFrame({"trial": trial, "cycle": _np.arange(len(self.start)), "start": self.start,
                                   "stop": self.stop, "frames": self.stop - self.start})
        self.discarded = pd.DataFrame({"trial": trial, "start": d["discarded_start"],
                                       "stop": d["discarded_stop"], "reason": d["discarded_reason"]})

    def __len__(self):
        return len(self.start)

    def __iter__(self):
        return iter(zip(self.start.tolist(), self.stop.tolist()))

    def __repr__(self):
        return "Cycles(%s: %d kept, %d discarded)" % (self.trial, len(self), len(self.discarded))


def detect_cycles(trial, frame="heading"):
    """The walking cycles of a :class:`Trial` (or a joints array (T, 15, 3) at 120 fps), with the
    discarded ones and why: the rule ingest applies, so a trial's cycles are those in /cycles.

    frame: the posture frame ingest would use ("heading" or "world"); in "heading" a cycle
    without forward displacement is discarded.
    """
    if not isinstance(trial, Trial):
        trial = Trial(trial)
    d = _core.split_trial(trial.joints, trial.fps, trial.trial, trial.subject, trial.path, frame)
    return Cycles(trial.trial, d)


def postures(joints, frame="heading"):
    """Postures (T, 36) of joints (T, 15, 3): the unit vectors of the 12 limbs (method.md §2),
    limb l in columns 3l..3l+2.

    frame: "heading" (x = the horizontal pelvis displacement from the first to the last frame,
    z = up: pass one cycle and its closing frame, ``joints[start:stop + 1]``, to get what the store
    holds for it) or "world" (CMU's axes). A :class:`Trial` is accepted for joints.
    """
    if isinstance(joints, Trial):
        joints = joints.joints
    return _core.postures(joints, frame)


def dsi(xn, xm, D=10, mu=0.0, boundary="cyclic"):
    """DSI synchronisation of two cycles (method.md §6): xn, xm (F, b) arrays.

    Returns (distance, path): D_{n,m} and the disparity path d(p) (int array of F, d(F-1) = 0);
    the synchronised cycle is ``xm[(p + path) % F]``. D: disparity range [-D, D], 0 <= D < F;
    mu >= 0: penalty per unit change of disparity; boundary: "cyclic" or "clamp".
    """
    return _core.dsi(xn, xm, int(D), float(mu), boundary)


def all_pairs(X, D=10, mu=0.0, boundary="cyclic", precision="double", threads=0, progress=None):
    """The synchronisation distances D_{n,m} of every ordered pair of cycles (method.md §6-§7).

    X: (N, F, b) array, N cycles of F samples of b values. Returns (N, N): out[n, m] = D_{n,m}
    (n the base, m the cycle synchronised onto it), 0 on the diagonal. The same kernel and the
    same oneTBB flow graph as the CLI's sync (nodes/allpairs.hpp), so the result is bitwise equal
    to the distances it stores for the same resampled cycles, whatever ``threads`` (0 = every
    core). The GIL is released while it runs; Ctrl-C stops it (KeyboardInterrupt).
    precision: "double" or "float" (the CLI's --precision). progress: see :class:`Store`.
    """
    return _run(_core.all_pairs, progress, X, int(D), float(mu), boundary, precision, int(threads))


def median(distances):
    """The median cycle of a distance matrix (N, N): the row with the smallest sum (ties: the
    lowest index), the CLI's rule (pipelines/sync.hpp select_median)."""
    return int(_core.median(distances))


from ._store import Store  # noqa: E402  (the store level uses the array level above)
