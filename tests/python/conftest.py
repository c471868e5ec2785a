"""Fixtures of the Python package's tests (run by ctest as test_python:<file>).

The real-data fixtures build their stores with the CLI binary ($GAITFLOW_BINARY, set by ctest),
so the Python results are compared with what the CLI stored. Without the CMU data ($GAITFLOW_DATA,
else ../shared/data/cmu beside the source tree) they fail when CI is set and skip loudly otherwise,
as the C++ real-data tests do (tests/tests_common.hpp).
"""
import os
import pathlib
import subprocess

import pytest

SOURCE = pathlib.Path(os.environ.get("GAITFLOW_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))
# A small subset of the paper's trials (3 subjects, AMC) keeps the CLI's runs short.
TRIALS = "02_01,02_02,07_01,07_02,07_03,35_01,35_02,35_03"
SYNC = dict(b=6, mu=0.05, D=20)


def data_dir():
    d = os.environ.get("GAITFLOW_DATA")
    if d:
        return d
    p = SOURCE.parent / "shared" / "data" / "cmu"
    return str(p.resolve()) if (p / "asfamc").is_dir() else ""


def require_data():
    d = data_dir()
    if not d:
        msg = "CMU data not found (set GAITFLOW_DATA)"
        if os.environ.get("CI"):
            pytest.fail(msg + "; CI is set")
        pytest.skip(msg)
    return d


def binary():
    b = os.environ.get("GAITFLOW_BINARY")
    if not b or not os.path.exists(b):
        pytest.fail("GAITFLOW_BINARY is not the gaitflow CLI (run the tests through ctest)")
    return b


def cli(*args, check=True):
    """Runs the CLI; returns its CompletedProcess (stdout and stderr as text)."""
    r = subprocess.run([binary(), *map(str, args)], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError("gaitflow %s: exit %d\n%s" % (" ".join(map(str, args)), r.returncode, r.stderr))
    return r


@pytest.fixture(scope="session")
def cmu():
    return require_data()


@pytest.fixture(scope="session")
def cli_store(tmp_path_factory, cmu):
    """A store ingested and synchronised (scope all and subject) by the CLI binary."""
    path = tmp_path_factory.mktemp("cli") / "cli.h5"
    cli("ingest", "--store", path, "--trials", TRIALS, "--data", cmu)
    for scope in ("all", "subject"):
        cli("sync", "--store", path, "--b", SYNC["b"], "--mu", SYNC["mu"], "--D", SYNC["D"], "--scope", scope)
    return path
