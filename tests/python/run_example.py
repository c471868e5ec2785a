"""test_python:example: runs an examples/ script into a temporary directory and checks its outputs
(fig2.png and confusion.png, non-trivial PNG files). The CMU data as in conftest.py."""
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(__file__))
from conftest import data_dir  # noqa: E402

script = sys.argv[1]
data = data_dir()
if not data:
    print("CMU data not found (set GAITFLOW_DATA)" + ("; CI is set" if os.environ.get("CI") else ": skipped"))
    sys.exit(1 if os.environ.get("CI") else 0)
with tempfile.TemporaryDirectory() as out:
    r = subprocess.run([sys.executable, script, out], env=dict(os.environ, GAITFLOW_DATA=data, MPLBACKEND="Agg"),
                       capture_output=True, text=True)
    print(r.stdout, r.stderr)
    assert r.returncode == 0, "example failed: exit %d" % r.returncode
    for name in ("fig2.png", "confusion.png"):
        p = os.path.join(out, name)
        assert os.path.exists(p) and os.path.getsize(p) > 10000, p
        assert open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n", p
    assert "accuracy" in r.stdout
print("example ok")
