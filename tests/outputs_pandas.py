#!/usr/bin/python3
"""pandas reads `gaitflow export --csv` as labelled tables equal to the store (issue 18).

Usage: outputs_pandas.py GAITFLOW_BINARY SOURCE_DIR. Real data: $GAITFLOW_DATA, else
SOURCE_DIR/../shared/data/cmu; without it the test fails under CI and is skipped (exit 77) otherwise.
"""
import os
import subprocess
import sys
import tempfile

import h5py
import numpy as np
import pandas as pd

gaitflow, source = sys.argv[1], sys.argv[2]
data = os.environ.get("GAITFLOW_DATA") or os.path.join(source, "..", "shared", "data", "cmu")
if not os.path.isdir(os.path.join(data, "asfamc")):
    print("CMU data not found (set GAITFLOW_DATA)")
    sys.exit(1 if os.environ.get("CI") else 77)


def run(*args):
    subprocess.run([gaitflow, *args], check=True, stdout=subprocess.DEVNULL)


with tempfile.TemporaryDirectory() as tmp:
    store, out = os.path.join(tmp, "p.h5"), os.path.join(tmp, "csv")
    run("ingest", "--store", store, "--data", data)
    run("identify", "--store", store, "--protocol", "fullcycle")
    run("export", "--store", store, "--csv", out)
    with h5py.File(store, "r") as f:
        cycles = pd.read_csv(os.path.join(out, "cycles.csv"))
        assert list(cycles.columns) == ["trial", "cycle", "subject", "start", "stop", "frames", "row"], cycles.columns
        assert (cycles["trial"] == f["cycles/trial"].asstr()[:]).all()
        assert (cycles["subject"].to_numpy() == f["cycles/subject"][:]).all()
        assert (cycles.groupby("trial")["cycle"].apply(lambda c: list(c) == list(range(len(c))))).all()

        postures = pd.read_csv(os.path.join(out, "postures.csv"))
        limbs = ["hip", "torso", "shoulders", "neck", "left_thigh", "right_thigh", "left_leg", "right_leg",
                 "left_arm", "right_arm", "left_forearm", "right_forearm"]
        cols = [f"{l}_{x}" for l in limbs for x in "xyz"]
        assert list(postures.columns) == ["trial", "cycle", "subject", "frame"] + cols, postures.columns
        # float_precision="round_trip": pandas' default fast parser may differ in the last bit
        exact = pd.read_csv(os.path.join(out, "postures.csv"), float_precision="round_trip")
        assert np.array_equal(exact[cols].to_numpy(), f["postures/data"][:]), "postures do not round-trip"

        key = list(f["identify"].keys())[0]
        g = f["identify"][key]
        conf = pd.read_csv(os.path.join(out, f"identify.{key}.confusion.csv"), dtype={"true": str, "predicted": str},
                           float_precision="round_trip")
        wide = conf.pivot(index="true", columns="predicted", values="percent")
        names = [f"{s:02d}" for s in g["subjects"][:]]
        assert list(wide.index) == names and list(wide.columns) == names
        assert np.array_equal(wide.to_numpy(), g["confusion"][:]), "confusion percent does not round-trip"
        counts = conf.pivot(index="true", columns="predicted", values="count")
        assert counts.to_numpy().sum() == len(g["true"][:])
        tests = pd.read_csv(os.path.join(out, f"identify.{key}.tests.csv"), dtype={"true": str, "predicted": str})
        assert (tests["true"] == [f"{s:02d}" for s in g["true"][:]]).all()
        assert abs(tests["correct"].mean() - g["accuracy"][()]) < 1e-12
        results = pd.read_csv(os.path.join(out, "identify_results.csv"))
        assert results.loc[0, "name"] == "fullcycle b10 D40 mu0.05 alpha1", results.loc[0, "name"]

        pca = pd.read_csv(os.path.join(out, "pca.csv"), float_precision="round_trip").set_index("component")
        assert np.array_equal(pca.loc[[f"pc{k}" for k in range(1, 37)], cols].to_numpy(), f["pca/components"][:])
print("ok: pandas reads the tidy export, labelled and bit for bit")
