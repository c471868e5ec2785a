#!/usr/bin/python3
"""Reading a gaitflow store with h5py: the data set, the PCA space, a model, identification runs.

Usage: /usr/bin/python3 examples/read_store.py STORE.h5      (e.g. out/paper/paper.h5)
Every group, dataset and attribute is described in docs/store.md.
"""
import sys
from collections import Counter

import h5py
import numpy as np

with h5py.File(sys.argv[1] if len(sys.argv) > 1 else "out/paper/paper.h5", "r") as f:
    print("store by", f.attrs["producer"], "schema_version", f.attrs["schema_version"])

    # Kept cycles per subject, and why the others were discarded.
    subjects = f["cycles/subject"][:]
    print("cycles per subject:", dict(sorted(Counter(subjects.tolist()).items())))
    print("discarded:", dict(Counter(f["cycles/discarded/reason"].asstr()[:])))

    # Postures of cycle 0: rows offsets[0]..offsets[1]-1 of /postures/data (12 limbs x 3 cosines).
    off = f["postures/offsets"][:]
    cycle0 = f["postures/data"][off[0]:off[1]].reshape(-1, 12, 3)
    print("cycle 0 (%s, frames %d..%d): %d postures" % (
        f["cycles/trial"].asstr()[0], f["cycles/start"][0], f["cycles/stop"][0] - 1, len(cycle0)))

    # The PCA space: how much variance b dimensions keep; project a posture to them.
    if "pca" in f:
        mean, comps = f["pca/mean"][:], f["pca/components"][:]
        kept = np.cumsum(f["pca/explained_variance_ratio"][:])
        print("variance kept by b = 10 dims: %.1f%%" % (100 * kept[9]))
        scores = (cycle0[0].ravel() - mean) @ comps[:10].T
        print("first posture's 10 PCA scores:", np.round(scores, 3))

    # The whole-action model: mean performance and sigma per phase, in PCA scores.
    for key in f.get("models", {}):
        if "all" in f["models"][key]:
            m = f["models"][key]["all"]
            print("action model %s: %d cycles, mean %s, mean sigma %.3f" % (
                key, m.attrs["n_cycles"], m["mean"].shape, m["sigma"][:].mean()))

    # Identification runs: parameters (attributes), accuracy, confusion (percent, rows = true).
    for key, r in f.get("identify", {}).items():
        a = r.attrs
        conf = r["confusion"][:]
        worst = int(np.argmin(np.diag(conf)))
        print("%-10s covariance %-6s alpha %-3g accuracy %5.1f%%  mean per-subject %5.1f%%  "
              "(hardest subject %02d: %.0f%%)" % (
                  a["protocol"], a["covariance"], a["alpha"], 100 * r["accuracy"][()],
                  100 * r["mean_class_accuracy"][()], r["subjects"][worst], conf[worst, worst]))

    # Sweeps (if any): one row per run, its /identify/<key> named in identify_key; find the best.
    results = ("accuracy", "mean_class_accuracy", "seconds", "tests", "identify_key")
    for key, s in f.get("sweeps", {}).items():
        acc = s["accuracy"][:]
        best = int(np.argmax(acc))
        params = {k: s[k][best] for k in s if k not in results}
        params = {k: v.decode() if isinstance(v, bytes) else v.item() for k, v in params.items()}
        print("sweep %s: best accuracy %.1f%% at %s" % (key, 100 * acc[best], params))
        if "identify_key" in s:
            print("  its run: /identify/" + s["identify_key"].asstr()[best])
