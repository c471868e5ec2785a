"""The array level (numpy in, numpy out) against the CLI's stored results on the real data."""
import os
import pathlib
import re

import numpy as np
import pytest

import gaitflow
from conftest import SYNC, cli


def test_version_is_the_clis():
    out = cli("--version").stdout.strip()
    assert out == gaitflow.producer
    assert out.startswith("gaitflow %s (" % gaitflow.__version__)


def test_issue_one_liner():
    X = np.random.default_rng(1).random((50, 120, 6))
    D = gaitflow.all_pairs(X, D=20, mu=0.05)
    assert D.shape == (50, 50)
    assert np.all(np.diag(D) == 0) and np.all(D[~np.eye(50, dtype=bool)] > 0)
    m = gaitflow.median(D)
    assert m == int(np.argmin(D.sum(axis=1)))


def stored_trial_joints(store, trial):
    return store.read("/trials/%s/joints" % trial)


def test_read_trial_amc_equals_the_stored_joints(cli_store, cmu):
    st = gaitflow.Store(cli_store)
    t = gaitflow.read_trial(os.path.join(cmu, "asfamc", "35", "35_01.amc"))  # ASF found beside it
    assert (t.subject, t.trial, t.format, t.fps) == (35, "35_01", "amc", 120.0)
    assert t.joints.shape[1:] == (15, 3)
    assert np.array_equal(t.joints, stored_trial_joints(st, "35_01"))  # bitwise: the same parser
    t2 = gaitflow.read_trial(os.path.join(cmu, "asfamc", "35", "35_01.amc"),
                             asf=os.path.join(cmu, "asfamc", "35", "35.asf"))
    assert np.array_equal(t2.joints, t.joints)


@pytest.mark.parametrize("fmt,ext", [("bvh", "bvh"), ("c3d", "c3d")])
def test_read_trial_bvh_c3d_equal_the_clis_ingest(tmp_path, cmu, fmt, ext):
    store = tmp_path / ("%s.h5" % fmt)
    cli("ingest", "--store", store, "--trials", "02_01", "--format", fmt, "--data", cmu)
    t = gaitflow.read_trial(os.path.join(cmu, fmt, "02", "02_01." + ext))
    assert t.format == fmt and t.subject == 2
    assert np.array_equal(t.joints, gaitflow.Store(store).read("/trials/02_01/joints"))
    c = gaitflow.detect_cycles(t)
    cyc = gaitflow.Store(store).cycles()
    assert c.start.tolist() == cyc["start"].tolist() and c.stop.tolist() == cyc["stop"].tolist()


def test_detect_cycles_and_postures_equal_the_store(cli_store, cmu):
    st = gaitflow.Store(cli_store)
    cycles = st.cycles()
    data, offsets, closing = st.read("/postures/data"), st.read("/postures/offsets"), st.read("/postures/closing")
    disc = st.discarded()
    for trial in ("02_01", "07_02", "35_03"):
        ss = trial[:2]
        t = gaitflow.read_trial(os.path.join(cmu, "asfamc", ss, trial + ".amc"))
        c = gaitflow.detect_cycles(t)
        mine = cycles[cycles["trial"] == trial]
        assert len(c) > 0
        assert c.start.tolist() == mine["start"].tolist() and c.stop.tolist() == mine["stop"].tolist()
        assert c.table["trial"].eq(trial).all() and c.table["cycle"].tolist() == list(range(len(c)))
        d = disc[disc["trial"] == trial]
        assert c.discarded["start"].tolist() == d["start"].tolist()
        assert c.discarded["reason"].tolist() == d["reason"].tolist()
        assert len(c.angle) == t.frames
        for row, (a, b) in zip(mine.index, c):
            P = gaitflow.postures(t.joints[a:b + 1])  # the cycle and its closing frame, heading frame
            assert P.shape == (b - a + 1, 36)
            assert np.array_equal(P[:-1], data[offsets[row]:offsets[row + 1]])
            assert np.array_equal(P[-1], closing[row])
    assert gaitflow.POSTURE_COLUMNS[0] == "hip_x" and gaitflow.POSTURE_COLUMNS[-1] == "right_forearm_z"


def sync_key(st, scope):
    keys = st.results()
    k = keys[(keys["kind"] == "sync") & (keys["scope"] == scope)]["key"]
    assert len(k) == 1
    return k.iloc[0]


def test_all_pairs_and_median_are_bitwise_the_clis(cli_store):
    st = gaitflow.Store(cli_store)
    for scope in ("all", "subject"):
        s = st.get_sync(sync_key(st, scope))
        for name, ss in s.sets.items():
            for threads in (1, 0):
                D = gaitflow.all_pairs(ss.resampled, D=SYNC["D"], mu=SYNC["mu"], threads=threads)
                assert D.tobytes() == ss.distance.tobytes(), (scope, name, threads)
            assert gaitflow.median(ss.distance) == ss.median


def test_dsi_path_is_the_stored_disparity(cli_store):
    st = gaitflow.Store(cli_store)
    s = st.get_sync(sync_key(st, "all"))["all"]
    base = s.resampled[s.median]
    for i in (0, 5, len(s.cycles) - 1):
        d, path = gaitflow.dsi(base, s.resampled[i], D=SYNC["D"], mu=SYNC["mu"])
        if i != s.median:
            assert np.array_equal(path, s.disparity[i])
            F = base.shape[0]
            assert np.array_equal(s.resampled[i][(np.arange(F) + path) % F], s.synchronized[i])
        assert d == s.distance[s.median, i]  # the fast kernels are bitwise equal (nodes/dsi.hpp)


def test_shape_and_parameter_errors():
    X = np.zeros((4, 30, 3))
    with pytest.raises(ValueError, match=r"X \(N cycles, F samples, b dimensions\): expected 3 dimensions"):
        gaitflow.all_pairs(np.zeros((4, 30)))
    with pytest.raises(gaitflow.UsageError) as e:
        gaitflow.all_pairs(X, D=30)  # D >= F
    assert e.value.exit_code == 2 and isinstance(e.value, ValueError) and isinstance(e.value, gaitflow.Error)
    with pytest.raises(gaitflow.UsageError, match="mu"):
        gaitflow.all_pairs(X, mu=-1)
    with pytest.raises(gaitflow.UsageError, match="boundary"):
        gaitflow.all_pairs(X, boundary="wrap")
    with pytest.raises(gaitflow.UsageError, match="threads"):
        gaitflow.all_pairs(X, threads=-1)
    with pytest.raises(gaitflow.UsageError, match="differ in shape"):
        gaitflow.dsi(np.zeros((30, 3)), np.zeros((31, 3)))
    with pytest.raises(gaitflow.UsageError, match="square"):
        gaitflow.median(np.zeros((3, 4)))
    with pytest.raises(gaitflow.UsageError, match=r"\(T, 15, 3\)"):
        gaitflow.postures(np.zeros((10, 14, 3)))


def test_file_errors_name_the_file_and_place(tmp_path):
    with pytest.raises(gaitflow.DataError, match="no such file") as e:
        gaitflow.read_trial(tmp_path / "99_01.bvh")
    assert e.value.exit_code == 3
    bad = tmp_path / "99_01.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    with pytest.raises(gaitflow.InputError) as e:
        gaitflow.read_trial(bad)
    assert e.value.file == str(bad) and re.match(r"line \d+", e.value.where), (e.value.file, e.value.where)
    assert str(bad) in str(e.value) and e.value.exit_code == 2
    amc = tmp_path / "98_01.amc"
    amc.write_text(":FULLY-SPECIFIED\n")
    with pytest.raises(gaitflow.DataError, match="no skeleton"):
        gaitflow.read_trial(amc)
    with pytest.raises(gaitflow.UsageError, match="format"):
        gaitflow.read_trial(tmp_path / "99_01.bvh", format="mp4")


def test_keyboard_interrupt_from_progress_stops_all_pairs():
    X = np.random.default_rng(2).random((400, 120, 6))
    seen = []

    def progress(p):
        seen.append(p.stages)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        gaitflow.all_pairs(X, D=40, mu=0.05, threads=1, progress=progress)
    assert seen and seen[0][0][0] == "all-pairs DSI" and seen[0][0][2] == 400 * 399
    assert seen[0][0][1] < 400 * 399  # stopped before the end
