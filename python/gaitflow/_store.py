"""The store level: gaitflow's commands on an HDF5 store, through the CLI's planner.

Every method runs the same planner and stage graph as the command of the same name (results
already in the store are reused, as the CLI reuses them) and returns a result object whose tables
are pandas DataFrames labelled with subject and trial names and whose arrays are numpy.
"""

import os

import numpy as np
import pandas as pd

from . import _core
from ._progress import run as _run


def _params(**kw):
    """The given keyword parameters (None = the engine's default, not passed)."""
    return {k: v for k, v in kw.items() if v is not None}


def cycle_name(trial, index, start, stop):
    """How gaitflow names a cycle: "35_14 cycle 0 (frames 16-183)" (frames [start, stop))."""
    return "%s cycle %d (frames %d\u2013%d)" % (trial, index, start, stop - 1)


class SyncSet:
    """One synchronised set (method.md §7): ``name`` ("all" or the subject "SS"), ``cycles``
    (DataFrame of its cycles, in row order: store row, subject, trial, cycle within the trial,
    start, stop, name), ``resampled`` and ``synchronized`` (N, F, b), ``distance`` (N, N),
    ``disparity`` (N, F), ``median`` (position of the median cycle in the set) and
    ``median_cycle`` (its row of ``cycles``)."""

    def __init__(self, d, labels):
        self.name = d["name"]
        self.cycles = labels.loc[d["cycles"]].reset_index(drop=True)
        self.resampled, self.synchronized = d["resampled"], d["synchronized"]
        self.distance, self.disparity = d["distance"], d["disparity"]
        self.median = int(d["median"])
        self.median_cycle = self.cycles.iloc[self.median]

    def distance_table(self):
        """``distance`` as a DataFrame labelled with the cycles' names (rows: base n)."""
        return pd.DataFrame(self.distance, index=self.cycles["name"], columns=self.cycles["name"])

    def __repr__(self):
        return "SyncSet(%s: %d cycles, median %s)" % (self.name, len(self.cycles), self.median_cycle["name"])


class SyncResult:
    """A synchronisation /sync/<key>: ``key``, ``params`` (b, mu, D, F, boundary, scope, precision),
    ``sets`` (name -> :class:`SyncSet`), ``explained`` (cumulative explained variance, b = 1..36),
    ``reused`` (read from the store), ``median_method`` ("exact" or "sampled"), ``pairs`` (ordered
    pairs the median search computed; 0 when reused) and ``seconds``."""

    def __init__(self, store, summary):
        d = _core.read_sync(store.path, summary["key"])
        labels = store.cycles()
        self.key, self.params = d["key"], d["params"]
        self.sets = {s["name"]: SyncSet(s, labels) for s in d["sets"]}
        self.explained = summary.get("explained")
        self.reused, self.seconds = summary.get("reused"), summary.get("seconds")
        self.median_method, self.pairs = summary.get("median_method"), summary.get("pairs")

    def __getitem__(self, name):
        return self.sets[name]

    @property
    def medians(self):
        """DataFrame: the median cycle of every set."""
        return pd.DataFrame([dict(set=n, **s.median_cycle.to_dict()) for n, s in self.sets.items()])

    def __repr__(self):
        return "SyncResult(%s, %d set(s))" % (self.key, len(self.sets))


class TrainResult:
    """Action models /models/<key>: ``key``, ``sync_key``, ``models`` (name -> dict of numpy
    ``mean``, ``sigma``, ``direction`` (F, b) and ``cycles`` (store rows)), ``table``
    (DataFrame: model, cycles) and whether the sync and the models were reused."""

    def __init__(self, d):
        self.key, self.sync_key = d["model_key"], d["sync_key"]
        self.sync_reused, self.model_reused, self.seconds = d["sync_reused"], d["model_reused"], d["seconds"]
        self.models = d["models"]
        self.table = pd.DataFrame({"model": list(self.models),
                                   "cycles": [m["n_cycles"] for m in self.models.values()]})

    def __repr__(self):
        return "TrainResult(%s, %d model(s))" % (self.key, len(self.models))


class IdentifyResult:
    """An identification /identify/<key>: ``accuracy``, ``mean_class_accuracy``, ``confusion``
    (DataFrame, percent, rows = true subject "SS", columns = predicted), ``confusion_counts``
    (the same in tests), ``tests`` (DataFrame: true, predicted, correct, trial, cycle within the
    trial, start, stop, cycle name, repeat, window, score), ``params``, ``sync`` and ``key``.
    With ``fusion`` "sum" or "vote": ``trials`` (DataFrame, one fused decision per query trial or
    cycle: trial, repeat, true, predicted, correct, tests), ``trial_accuracy`` and
    ``trial_mean_class_accuracy``; else ``trials`` is None."""

    def __init__(self, store, d):
        names = ["%02d" % s for s in d["subjects"]]
        self.key, self.sync_key, self.params, self.sync = d["key"], d["sync_key"], d["params"], d["sync"]
        self.accuracy, self.mean_class_accuracy = d["accuracy"], d["mean_class_accuracy"]
        self.seconds = d["seconds"]
        self.confusion = pd.DataFrame(d["confusion"], index=pd.Index(names, name="true"),
                                      columns=pd.Index(names, name="predicted"))
        self.test_cycles = d.get("test_cycles", "/cycles")
        # False for a group stored without its per-test arrays (sweep's default): `tests` and
        # `confusion_counts` are then empty and `n_tests` says how many tests there were.
        self.tests_kept = bool(d.get("tests_kept", True))
        self.n_tests = int(d.get("n_tests", len(d["true"])))
        self.not_testable = dict(zip(["%02d" % s for s in d.get("not_testable", [])],
                                     d.get("not_testable_reason", [])))
        if self.test_cycles == "/cycles":
            rows = store.cycles().loc[d["cycle"]].reset_index(drop=True)
        else:  # holdout xformat: the rows point into /xformat, which cycles() does not list
            n = len(d["cycle"])
            rows = pd.DataFrame({"trial": [None] * n, "cycle": d["cycle"], "start": [None] * n,
                                 "stop": [None] * n, "name": [None] * n})
        truth = ["%02d" % s for s in d["true"]]
        pred = ["%02d" % s for s in d["predicted"]]
        self.tests = pd.DataFrame({"true": truth, "predicted": pred,
                                   "correct": np.asarray(truth) == np.asarray(pred),
                                   "trial": rows["trial"], "cycle": rows["cycle"], "start": rows["start"],
                                   "stop": rows["stop"], "name": rows["name"], "repeat": d["repeat"],
                                   "window": d["window"], "score": d["score"]})
        counts = pd.crosstab(pd.Categorical(truth, categories=names), pd.Categorical(pred, categories=names),
                             dropna=False)
        counts.index.name, counts.columns.name = "true", "predicted"
        self.confusion_counts = counts
        self.trials, self.trial_accuracy, self.trial_mean_class_accuracy = None, None, None
        if "trial_id" in d:
            t_true = ["%02d" % s for s in d["trial_true"]]
            t_pred = ["%02d" % s for s in d["trial_predicted"]]
            self.trials = pd.DataFrame({"trial": list(d["trial_id"]), "repeat": d["trial_repeat"], "true": t_true,
                                        "predicted": t_pred, "correct": np.asarray(t_true) == np.asarray(t_pred),
                                        "tests": d["trial_tests"]})
            self.trial_accuracy = d["trial_accuracy"]
            self.trial_mean_class_accuracy = d["trial_mean_class_accuracy"]

    def __repr__(self):
        return "IdentifyResult(%s, accuracy %.4f over %d tests)" % (self.params["protocol"], self.accuracy,
                                                                     len(self.tests))


class SweepResult:
    """A sweep /sweeps/<key>: ``table`` (DataFrame, one row per grid point: its parameters, a
    readable ``name``, accuracy, mean_class_accuracy, tests, seconds, computed, identify_key) and
    ``best`` (the row of the CLI's best-point rule)."""

    def __init__(self, d):
        self.key, self.seconds = d["key"], d["seconds"]
        self.table = pd.DataFrame(d["rows"])
        order = sorted(range(len(self.table)), key=lambda i: (-self.table["accuracy"][i],
                                                               -self.table["mean_class_accuracy"][i], i))
        self.best = self.table.iloc[order[0]] if order else None

    def __repr__(self):
        return "SweepResult(%s, %d points)" % (self.key, len(self.table))


class Store:
    """A gaitflow HDF5 store (docs/store.md), read and written through the CLI's engine.

    Long calls take ``progress``: None (a tqdm bar when tqdm is installed), False (quiet), or a
    callable called about every 0.1 s with a :class:`gaitflow.Progress` (its ``stages``: (name,
    done, total, unit) tuples). An exception it raises, or Ctrl-C, stops the call and comes out of
    it (KeyboardInterrupt for Ctrl-C) with the store unchanged (sweep: as the CLI's, the stages
    finished before are kept). ``threads``: 0 = every core; results never depend on it.
    """

    def __init__(self, path):
        self.path = os.fspath(path)

    def __repr__(self):
        return "Store(%r)" % self.path

    # --- commands ---------------------------------------------------------------------------

    def ingest(self, data=None, trials="paper", format="auto", frame="heading", threads=0, force=False,
               progress=None):
        """``gaitflow ingest``: parses the trials ("paper", "all" or "SS_TT,SS_TT,...") from the
        CMU data directory ``data`` (None: $GAITFLOW_DATA, data/cmu, ../shared/data/cmu) and
        (re)writes the store. Returns a dict of counts (trials, cycles, discarded, postures)."""
        if not isinstance(trials, str):
            trials = ",".join(trials)
        return _run(_core.ingest, progress, self.path, "" if data is None else os.fspath(data), trials, format,
                    frame, int(threads), bool(force))

    def sync(self, b=None, mu=None, D=None, F=None, boundary=None, scope=None, precision=None, threads=0,
             force=False, progress=None, median=None, median_bound=None, confidence=None, seed=None,
             distances=None, stream=None):
        """``gaitflow sync``: the PCA space, all-pairs DSI distances, the median and every cycle
        synchronised to it (defaults: the CLI's, b=10 mu=0.05 D=40 F=longest cycle, cyclic,
        scope all, double). ``median`` ("exact" | "sampled"), ``median_bound``, ``confidence``,
        ``seed``, ``distances`` ("auto" | "all" | "none") and ``stream`` ("auto" | "on" | "off":
        the streamed path of issue 19, docs/scaling.md) are the CLI's options of the same names.
        Returns a :class:`SyncResult`."""
        p = _params(b=b, mu=mu, D=D, F=F, boundary=boundary, scope=scope, precision=precision, median=median,
                    median_bound=median_bound, confidence=confidence, seed=seed, distances=distances,
                    stream=stream)
        s = _run(_core.sync, progress, self.path, p, int(threads), bool(force))
        return SyncResult(self, s)

    def train(self, b=None, mu=None, D=None, F=None, boundary=None, scope=None, precision=None, d=None,
              ends=None, splice_window=None, threads=0, progress=None):
        """``gaitflow train``: one action model per synchronised set. Returns a :class:`TrainResult`."""
        p = _params(b=b, mu=mu, D=D, F=F, boundary=boundary, scope=scope, precision=precision, d=d, ends=ends,
                    splice_window=splice_window)
        return TrainResult(_run(_core.train, progress, self.path, p, int(threads)))

    def identify(self, protocol=None, threads=0, progress=None, **params):
        """``gaitflow identify``: a leave-one-out protocol ("fullcycle", "subseq", "subseq-all",
        "kfold"). Parameters as the CLI's options: alpha, d, repeats, folds, seed, covariance,
        pca_scope, holdout, method, fusion, fusion_unit, exclude (list of subjects, default [55]), skip_ineligible, and the sync
        parameters b, mu, D, F, boundary, precision. Returns an :class:`IdentifyResult`."""
        p = _params(protocol=protocol, **params)
        return IdentifyResult(self, _run(_core.identify, progress, self.path, p, int(threads)))

    def sweep(self, grid, threads=0, progress=None, **params):
        """``gaitflow sweep``: identification over a grid ("mu=0,0.05 D=20,40 alpha=0:2:1"; or a
        dict {"mu": [0, 0.05], ...}). Other parameters as :meth:`identify` (the base of the points)
        plus ``yes`` (allow a long sweep), ``max_in_flight`` and ``commit_points``. Returns a :class:`SweepResult`.
        Interrupted, it keeps the stages it finished (as the CLI) and raises KeyboardInterrupt."""
        grid = _grid_text(grid)
        return SweepResult(_run(_core.sweep, progress, self.path, grid, _params(**params), int(threads)))

    def plan(self, command, dot=False, threads=0, **params):
        """The stage plan of a command ("sync", "train", "identify", "sweep" with grid=) against
        this store, as ``gaitflow plan <command>`` prints it (Graphviz DOT when ``dot``); no work."""
        if "grid" in params:
            params["grid"] = _grid_text(params["grid"])
        return _core.plan(command, self.path, _params(**params), int(threads), bool(dot))

    # --- reading ------------------------------------------------------------------------------

    def cycles(self):
        """The kept cycles (/cycles) as a DataFrame indexed by store row: subject ("SS"), trial,
        cycle (index within the trial), start, stop (frames [start, stop)) and name."""
        d = _core.read_cycles(self.path)
        trial = pd.Series(d["trial"])
        t = pd.DataFrame({"subject": ["%02d" % s for s in d["subject"]], "trial": trial,
                          "cycle": trial.groupby(trial).cumcount().to_numpy(), "start": d["start"],
                          "stop": d["stop"]})
        t["name"] = [cycle_name(*r) for r in zip(t["trial"], t["cycle"], t["start"], t["stop"])]
        t.index.name = "row"
        return t

    def discarded(self):
        """The discarded cycles (/cycles/discarded): trial, start, stop, reason."""
        d = _core.read_cycles(self.path)
        return pd.DataFrame({"trial": d.get("discarded_trial", []), "start": d.get("discarded_start", []),
                             "stop": d.get("discarded_stop", []), "reason": d.get("discarded_reason", [])})

    def read(self, path):
        """A dataset of the store as a numpy array (strings as a list), e.g. "/postures/data"."""
        return _core.read(self.path, path)

    def get_sync(self, key):
        """A stored /sync/<key> as a :class:`SyncResult`."""
        return SyncResult(self, {"key": key})

    def get_identify(self, key):
        """A stored /identify/<key> as an :class:`IdentifyResult`."""
        return IdentifyResult(self, _core.read_identify(self.path, key))

    def results(self):
        """Every stored result (sync, models, identify, analysis, sweeps) with its parameters: a
        DataFrame with kind, key, path, stale (why it no longer matches the ingested data, "" when
        current) and one column per parameter attribute (b, mu, D, F, ..., accuracy)."""
        rows = []
        for r in _core.results(self.path):
            row = {"kind": r["kind"], "key": r["key"], "path": r["path"], "stale": r["stale"]}
            for k, v in r["attrs"].items():
                if k not in row and k != "ingest_id":
                    row[k] = v
            rows.append(row)
        return pd.DataFrame(rows, columns=None if rows else ["kind", "key", "path", "stale"])


def _grid_text(grid):
    """A grid as the CLI's --grid text ("mu=0,0.05 D=20,40") from text or a dict of lists."""
    if isinstance(grid, str):
        return grid
    parts = []
    for k, vals in dict(grid).items():
        if isinstance(vals, (str, int, float)):
            vals = [vals]
        parts.append("%s=%s" % (k, ",".join(repr(v) if isinstance(v, float) else str(v) for v in vals)))
    return " ".join(parts)
