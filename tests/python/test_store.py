"""The store level (Store) against the CLI's stored results: same planner, same results."""
import hashlib
import os
import re
import shutil

import numpy as np
import pandas as pd
import pytest

import gaitflow
from conftest import SYNC, TRIALS, cli


def digest(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


@pytest.fixture(scope="module")
def py_store(tmp_path_factory, cmu):
    """The same trials ingested and synchronised from Python."""
    path = tmp_path_factory.mktemp("py") / "py.h5"
    st = gaitflow.Store(path)
    seen = []
    s = st.ingest(data=cmu, trials=TRIALS, progress=lambda p: seen.append(p))
    assert s["trials"] == len(TRIALS.split(",")) and s["cycles"] > 0
    return st


def test_ingest_equals_the_clis(py_store, cli_store):
    mine, theirs = py_store.cycles(), gaitflow.Store(cli_store).cycles()
    pd.testing.assert_frame_equal(mine, theirs)
    for ds in ("/postures/data", "/postures/closing", "/postures/offsets"):
        assert py_store.read(ds).tobytes() == gaitflow.Store(cli_store).read(ds).tobytes()
    assert mine["subject"].iloc[0] == "02" and mine["name"].iloc[0].startswith("02_01 cycle 0 (frames ")


def test_sync_equals_the_clis_bitwise(py_store, cli_store):
    theirs = gaitflow.Store(cli_store)
    for scope in ("all", "subject"):
        s = py_store.sync(scope=scope, **SYNC)
        assert not s.reused and s.params["scope"] == scope and s.params["D"] == SYNC["D"]
        t = theirs.get_sync(s.key)  # the same key: the same planner
        assert s.sets.keys() == t.sets.keys()
        for name in s.sets:
            a, b = s[name], t[name]
            for attr in ("distance", "resampled", "synchronized", "disparity"):
                assert getattr(a, attr).tobytes() == getattr(b, attr).tobytes(), (scope, name, attr)
            assert a.median == b.median and a.median_cycle["name"] == b.median_cycle["name"]
        again = py_store.sync(scope=scope, **SYNC)
        assert again.reused  # the store is the cache, as for the CLI
    s = py_store.get_sync(py_store.sync(scope="subject", **SYNC).key)
    assert set(s.sets) == {"02", "07", "35"}
    assert list(s["35"].cycles["subject"].unique()) == ["35"]
    m = s.medians
    assert list(m.columns[:3]) == ["set", "subject", "trial"] and len(m) == 3
    dt = s["02"].distance_table()
    assert dt.index[0].startswith("02_0") and dt.shape == s["02"].distance.shape


def test_train_and_identify_equal_the_clis(py_store, cli_store):
    tr = py_store.train(scope="subject", **SYNC)
    assert set(tr.models) == {"02", "07", "35"} and tr.sync_reused
    assert tr.table["cycles"].sum() == len(py_store.cycles())
    r = py_store.identify(**SYNC)
    out = cli("identify", "--store", cli_store, "--b", SYNC["b"], "--mu", SYNC["mu"], "--D", SYNC["D"]).stdout
    theirs = gaitflow.Store(cli_store).get_identify(r.key)  # the CLI stored the same key
    assert r.accuracy == theirs.accuracy and r.mean_class_accuracy == theirs.mean_class_accuracy
    assert np.array_equal(r.confusion.to_numpy(), theirs.confusion.to_numpy())
    assert list(r.confusion.index) == ["02", "07", "35"] and r.confusion.index.name == "true"
    assert r.tests["true"].isin(["02", "07", "35"]).all()
    assert r.tests["trial"].str.match(r"\d\d_\d\d").all()
    assert (r.tests["correct"] == (r.tests["true"] == r.tests["predicted"])).all()
    assert r.confusion_counts.to_numpy().sum() == len(r.tests)
    assert r.accuracy == pytest.approx(r.tests["correct"].mean())
    assert r.key in out


def test_identify_fusion_gives_one_decision_per_trial(py_store, cli_store):
    r = py_store.identify(holdout="trial", fusion="vote", **SYNC)
    assert r.params["fusion"] == "vote" and r.params["fusion_unit"] == "trial" and "_fvote" in r.key
    t = r.trials
    assert t is not None and set(t["trial"]) == set(r.tests["trial"])  # every tested trial, once
    assert t["trial"].is_unique and t["tests"].sum() == len(r.tests)
    assert r.trial_accuracy == pytest.approx(t["correct"].mean())
    cli("identify", "--store", cli_store, "--b", SYNC["b"], "--mu", SYNC["mu"], "--D", SYNC["D"],
        "--holdout", "trial", "--fusion", "vote")
    theirs = gaitflow.Store(cli_store).get_identify(r.key)
    assert theirs.trials.equals(t) and theirs.trial_accuracy == r.trial_accuracy
    assert py_store.identify(**SYNC).trials is None  # no fusion: per-test results only


def test_results_lists_every_stored_result(py_store):
    py_store.identify(**SYNC)
    t = py_store.results()
    assert {"sync", "models", "identify"} <= set(t["kind"])
    sync = t[t["kind"] == "sync"]
    assert set(sync["scope"]) == {"all", "subject"} and (sync["D"] == SYNC["D"]).all()
    assert (t["stale"] == "").all()
    ident = t[t["kind"] == "identify"]
    assert ident["accuracy"].between(0, 1).all()


def test_plan_is_the_clis(py_store, cli_store):
    text = py_store.plan("identify", **SYNC)
    assert text.startswith("gaitflow identify") and "identify" in text.splitlines()[-1]
    cli_text = cli("plan", "sync", "--store", py_store.path, "--b", 4, "--D", 10).stdout
    mine = py_store.plan("sync", b=4, D=10)
    def strip(text):  # the costs are timed kernels: drop them
        return [re.sub(r"~?<?[0-9.]+ s\b", "T", line) for line in text.splitlines()]

    assert strip(mine) == strip(cli_text) and len(strip(mine)) == 7
    assert "digraph" in py_store.plan("sync", b=4, D=10, dot=True)


def test_sweep(py_store):
    r = py_store.sweep({"mu": [0.05], "D": [SYNC["D"]]}, b=SYNC["b"])
    assert len(r.table) == 1 and r.table["mu"][0] == 0.05
    assert r.best["accuracy"] == r.table["accuracy"].max()
    assert "mu=0.05" in r.table["name"][0]
    assert (py_store.results()["kind"] == "sweeps").any()


def test_keyboard_interrupt_leaves_the_store_unchanged(py_store, tmp_path, cmu):
    # A store is its root and its parts directory, which the root names after its own file name:
    # copy both, under the same name.
    src = str(py_store.path)
    path = tmp_path / os.path.basename(src)
    shutil.copy(src, path)
    if os.path.isdir(src + ".parts"):
        shutil.copytree(src + ".parts", str(path) + ".parts")
    before = digest(path)
    st = gaitflow.Store(path)
    calls = []

    def stop(p):  # raises once the all-pairs pass is under way
        calls.append(p)
        if p.stages and p.stages[-1][0].startswith("all-pairs") and p.stages[-1][1] > 0:
            raise KeyboardInterrupt

    # About 5e9 DP cells (12 cycles, 132 pairs of F x (2D+1)): ~1 s of all-pairs work on 2 cores, so
    # the 0.1 s progress polls see it under way. F = 1000, D = 400 finished before the first poll on
    # a quiet machine. The paths stage (F x (F+2D) per thread) is never reached.
    slow = dict(b=10, mu=0.01, D=2000, F=10000, scope="all")
    with pytest.raises(KeyboardInterrupt):
        st.sync(progress=stop, **slow)
    assert calls[-1].stages[-1][1] < calls[-1].stages[-1][2]  # stopped before the end
    assert digest(path) == before
    name = os.path.basename(src)
    assert not [f for f in os.listdir(tmp_path) if f not in (name, name + ".lock", name + ".parts")]  # no temp file left
    def stop_now(p):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        st.ingest(data=cmu, trials="paper", progress=stop_now)
    assert digest(path) == before
    assert not [f for f in os.listdir(tmp_path) if f not in (name, name + ".lock", name + ".parts")]
    # and the store still works: the same sync then runs to the end
    s = st.sync(progress=False, b=3, mu=0.02, D=7, scope="all")
    assert not s.reused and digest(path) != before


def test_sync_stream_and_median_options_equal_the_clis(tmp_path, cmu):
    """sync(stream=, median=, ...) are the CLI's --stream, --median, ...: the streamed store is
    bitwise the in-memory one and the CLI's, and a bad value is a UsageError naming it."""
    opts = dict(b=4, mu=0.02, D=6, scope="all", median="sampled", confidence=0.99, seed=3)
    stores = {}
    for mode in ("on", "off"):
        path = tmp_path / (mode + ".h5")
        cli("ingest", "--store", path, "--trials", TRIALS, "--data", cmu)
        st = gaitflow.Store(path)
        s = st.sync(stream=mode, progress=False, **opts)
        assert not s.reused and s.median_method == "sampled" and s.pairs > 0
        stores[mode] = (st, s)
    (on, s_on), (off, s_off) = stores["on"], stores["off"]
    assert s_on.key == s_off.key
    for attr in ("resampled", "synchronized", "disparity"):
        assert getattr(s_on["all"], attr).tobytes() == getattr(s_off["all"], attr).tobytes(), attr
    assert s_on["all"].median == s_off["all"].median
    cli("sync", "--store", tmp_path / "off.h5", "--b", 4, "--mu", 0.02, "--D", 6, "--scope", "all",
        "--median", "sampled", "--confidence", 0.99, "--seed", 3, "--stream", "on", "--force")
    again = gaitflow.Store(tmp_path / "off.h5").get_sync(s_off.key)
    assert again["all"].synchronized.tobytes() == s_on["all"].synchronized.tobytes()
    with pytest.raises(gaitflow.UsageError, match="stream"):
        on.sync(stream="sometimes", **opts)
    with pytest.raises(gaitflow.UsageError, match="scope"):
        on.sync(stream="on", b=4, mu=0.02, D=6, scope="subject")


def test_store_errors(tmp_path, py_store):
    notstore = tmp_path / "x.h5"
    notstore.write_text("not hdf5")
    with pytest.raises(gaitflow.StoreError) as e:
        gaitflow.Store(notstore).cycles()
    assert e.value.exit_code == 4 and str(notstore) in str(e.value)
    with pytest.raises(gaitflow.UsageError, match="unknown parameter 'mue'"):
        py_store.identify(mue=0.1)
    with pytest.raises(gaitflow.UsageError, match="scope must be subject"):
        py_store.identify(scope="all")
    with pytest.raises(gaitflow.UsageError):
        py_store.sync(b=99)
    with pytest.raises(gaitflow.UsageError) as e:  # not a CMU data directory
        gaitflow.Store(tmp_path / "new.h5").ingest(data=str(tmp_path), trials="02_01")
    assert e.value.exit_code == 2 and str(tmp_path) in str(e.value)
    assert not (tmp_path / "new.h5").exists()
