#!/usr/bin/python3
"""Python's all_pairs against the CLI's all-pairs stage, on the paper set and on N = 1,000.

    PYTHONPATH=build/python /usr/bin/python3 bench/python_allpairs.py [--cli build/pipelines/gaitflow]
        [--data DIR] [--out DIR] [--sizes paper,1000] [--b 10 --mu 0.05 --D 40] [--threads 0] [--repeat 3]

For each set: the CLI's `gaitflow --progress json sync --force` (the seconds of its stage_end event
"all-pairs DSI, scope all": the sync stage's bar, which is open from the start of the run to its
end, so it also holds the PCA, the resampling and the N synchronising paths), then Python's
gaitflow.all_pairs on the same resampled cycles (/sync/<key>/resampled; the result is checked to be
bitwise the CLI's stored distances), and Python's Store.sync(force=True) against the CLI's sync
command time (the same planner: equal work). The 1,000-cycle set is made by `gaitflow augment`
from the paper set's real cycles. Times: best of --repeat runs.
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

import gaitflow


def cli_sync(cli, store, a):
    """(all-pairs stage seconds, command seconds) of the CLI's sync --force."""
    cmd = [cli, "--progress", "json", "sync", "--store", store, "--b", str(a.b), "--mu", str(a.mu), "--D", str(a.D),
           "--threads", str(a.threads), "--force"]
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    stage = None
    for line in r.stderr.splitlines():
        if line.startswith("{"):
            e = json.loads(line)
            if e.get("event") == "stage_end" and e.get("stage", "").startswith("all-pairs DSI"):
                stage = e["seconds"]
    total = float(re.search(r"\(F = \d+, ([0-9.]+) s\)", r.stdout).group(1))
    return stage, total


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--cli", default=os.path.join(here, "..", "build", "pipelines", "gaitflow"))
    ap.add_argument("--data", default=None)
    ap.add_argument("--out", default=None, help="directory for the stores (default: a temporary one)")
    ap.add_argument("--sizes", default="paper,1000")
    ap.add_argument("--b", type=int, default=10)
    ap.add_argument("--mu", type=float, default=0.05)
    ap.add_argument("--D", type=int, default=40)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="gaitflow_bench_")
    paper = os.path.join(out, "paper.h5")
    if not os.path.exists(paper):
        subprocess.run([a.cli, "-q", "ingest", "--store", paper, "--trials", "paper"] +
                       (["--data", a.data] if a.data else []), check=True)
    print("gaitflow %s, %d hardware threads, threads=%d, b=%d mu=%g D=%d, best of %d" %
          (gaitflow.__version__, gaitflow._core.hardware_threads(), a.threads, a.b, a.mu, a.D, a.repeat))
    print("%-6s %5s %4s | %10s %10s %6s | %10s %10s %6s" % ("set", "N", "F", "CLI stage", "py pairs", "ratio",
                                                           "CLI sync", "py sync", "ratio"))
    for size in a.sizes.split(","):
        store = paper
        if size != "paper":
            store = os.path.join(out, "n%s.h5" % size)
            if not os.path.exists(store):
                subprocess.run([a.cli, "-q", "augment", "--store", paper, "--cycles", size, "--out", store], check=True)
        runs = [cli_sync(a.cli, store, a) for _ in range(a.repeat)]
        cli_stage, cli_total = min(r[0] for r in runs), min(r[1] for r in runs)
        st = gaitflow.Store(store)
        s = st.sync(b=a.b, mu=a.mu, D=a.D, scope="all", progress=False)  # reused: what the CLI stored
        ss = s["all"]
        t_pairs, D = best(lambda: gaitflow.all_pairs(ss.resampled, D=a.D, mu=a.mu, threads=a.threads,
                                                     progress=False), a.repeat)
        assert D.tobytes() == ss.distance.tobytes(), "Python's distances differ from the CLI's"
        t_sync, _ = best(lambda: st.sync(b=a.b, mu=a.mu, D=a.D, scope="all", threads=a.threads, force=True,
                                         progress=False), a.repeat)
        N, F = ss.resampled.shape[:2]
        print("%-6s %5d %4d | %9.3fs %9.3fs %6.3f | %9.3fs %9.3fs %6.3f" %
              (size, N, F, cli_stage, t_pairs, t_pairs / cli_stage, cli_total, t_sync, t_sync / cli_total))
        sys.stdout.flush()
    print("(ratio = Python / CLI; the CLI stage also holds the PCA, resampling and paths: see the docstring)")


if __name__ == "__main__":
    main()
