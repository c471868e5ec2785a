#!/usr/bin/python3
"""scripts/openset_stats.py on `gaitflow openset --queries-csv` of the paper set (issue 17 item 2).

Usage: openset_stats_check.py GAITFLOW_BINARY SOURCE_DIR. Real data: $GAITFLOW_DATA, else
SOURCE_DIR/../shared/data/cmu; without it the test fails under CI and is skipped (exit 77) otherwise.
Checks that the script's raw-score EER is the one gaitflow stores (the same queries, the same
ROC), and that its nested statistics never score a query with itself or its trial (a genuine
query's nearest own-subject cycle at distance 0 would be itself) or, for a leave-one-subject-out
query, with its subject. Then scripts/openset_trials.py on `--queries-csv` and `--windows-csv`:
its trial mean and window mean rows are gaitflow's raw and win-mean trial figures (EER and the
nested rates, recomputed in Python).
"""
import io
import os
import subprocess
import sys
import tempfile
from contextlib import redirect_stdout

import h5py
import numpy as np

gaitflow, source = sys.argv[1], sys.argv[2]
data = os.environ.get("GAITFLOW_DATA") or os.path.join(source, "..", "shared", "data", "cmu")
if not os.path.isdir(os.path.join(data, "asfamc")):
    print("CMU data not found (set GAITFLOW_DATA)")
    sys.exit(1 if os.environ.get("CI") else 77)
sys.path.insert(0, os.path.join(source, "scripts"))
import openset_stats as st  # noqa: E402

with tempfile.TemporaryDirectory() as tmp:
    store, table, windows = os.path.join(tmp, "p.h5"), os.path.join(tmp, "q.csv"), os.path.join(tmp, "w.csv")
    subprocess.run([gaitflow, "ingest", "--store", store, "--data", data], check=True, stdout=subprocess.DEVNULL)
    subprocess.run([gaitflow, "openset", "--store", store, "--queries-csv", table, "--windows-csv", windows,
                    "--strangers",
                    os.path.join(data, "asfamc", "10"), os.path.join(data, "asfamc", "46")],
                   check=True, stdout=subprocess.DEVNULL)
    with h5py.File(store, "r") as f:
        (key,) = f["openset"].keys()
        stored = f["openset"][key]["raw"].attrs["cycle_eer"]
        stored_train = f["openset"][key]["raw"].attrs["cycle_eer_training"]
        trial_attrs = {nm: dict(f["openset"][key][nm].attrs) for nm in ("raw", "win-mean")}
    subjects, queries = st.read(table)
    kinds = {k: [q for q in queries if q["kind"] == k] for k in ("genuine", "loso", "stranger")}
    assert len(kinds["genuine"]) == 111 and len(kinds["loso"]) == 124 and kinds["stranger"], \
        {k: len(v) for k, v in kinds.items()}
    best = {k: np.array([np.nanmax(q["raw"]) for q in v]) for k, v in kinds.items()}
    mine = st.eer(best["genuine"], np.concatenate([best["loso"], best["stranger"]]))[0]
    assert abs(mine - stored) < 1e-12, (mine, stored)
    assert abs(st.eer(best["genuine"], best["loso"])[0] - stored_train) < 1e-12
    st.add_vectors(subjects, queries)
    for q in kinds["genuine"]:
        own = subjects.index(q["subject"])
        assert -q["nn"][own] > 1e-9, q["id"] + ": scored with itself"
    for q in kinds["loso"]:
        own = subjects.index(q["subject"])
        assert np.isnan(q["nn"][own]) and np.isnan(q["lda"][own]), q["id"] + ": its subject is in its training set"
    out = io.StringIO()
    with redirect_stdout(out):
        st.main(table)
    text = out.getvalue()
    line = next(x for x in text.splitlines() if x.startswith("raw best"))
    assert line.split()[2] == "%.1f%%" % (100 * stored), (line, stored)
    assert "lda best" in text and "raw + nn fused" in text and "trial level" in text, text
    import openset_trials as ot  # noqa: E402
    out = io.StringIO()
    with redirect_stdout(out):
        ot.main(table, windows)
    rows = {x[:15].strip(): x for x in out.getvalue().splitlines()}
    for row, nm in (("cycles mean", "raw"), ("windows mean", "win-mean")):
        a = trial_attrs[nm]
        want = "EER %5.1f%%  training %5.1f%%" % (100 * a["trial_eer"], 100 * a["trial_eer_training"])
        nested = "nested: named %5.1f%% LOSO unknown %5.1f%%" % (100 * a["trial_genuine_named_nested"],
                                                                 100 * a["trial_loso_rejected_nested"])
        assert want in rows[row] and nested in rows[row], (rows[row], want, nested)
print("openset_stats: raw EER %.1f%% as stored; nested statistics leave every query out" % (100 * stored))
