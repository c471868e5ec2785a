#!/usr/bin/python3
"""How busy one command kept its cores, from a `perf sched record` of it (docs/performance.md, "Sweeps").

usage: scripts/sched_idle.py SCHED.DATA COMM THREADS [SERIAL_MS]
  e.g. perf sched record -o s.data -- build/pipelines/gaitflow sweep --store S --grid '...' --threads 2
       /usr/bin/python3 scripts/sched_idle.py s.data gaitflow 2 1

A thread of COMM is active while it runs or is runnable (waiting for a core). Over the command's
span (its threads' first to last event) it uses min(THREADS, active threads) cores; `idle` is
THREADS x span less that: the core-seconds it left unused by its own doing (sleeping, waiting on
the disk, a thread not started yet). On a shared machine the span stretches with the load, so
the line `idle-machine model` also reads the trace independently of the load: the running time
in segments where fewer than THREADS threads were active is serial (it would take as long on an
idle machine), that in segments where THREADS or more were is parallel (over THREADS), and the
segments where none was are waits; wall = serial + parallel / THREADS + waits, utilisation =
(serial + parallel) / (THREADS x wall). SERIAL_MS: also list each serial segment whose running
time exceeds it.
"""
import collections
import subprocess
import sys


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    data, comm, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    serial_ms = float(sys.argv[4]) if len(sys.argv) > 4 else None
    out = subprocess.run(["perf", "sched", "timehist", "-i", data, "--state"], capture_output=True, text=True,
                         check=True).stdout
    active_iv, running_iv = [], []
    per = collections.defaultdict(collections.Counter)
    prev = {}
    for line in out.splitlines():
        f = line.split()
        if len(f) < 7 or not f[0][0].isdigit():
            continue
        try:
            t = float(f[0])
            wait, delay, run = (float(x) / 1e3 for x in f[-4:-1])
        except ValueError:
            continue
        name = " ".join(f[2:-4])
        if not name.startswith(comm + "["):
            continue
        runnable = wait if prev.get(name) == "R" else delay  # preempted: the whole wait; woken: the delay
        active_iv.append((t - run - runnable, t))
        running_iv.append((t - run, t))
        per[name]["running"] += run
        per[name]["runnable"] += runnable
        if prev.get(name) not in (None, "R"):
            per[name]["sleeping"] += wait - delay
        prev[name] = f[-1]
    if not active_iv:
        sys.exit(f"no events of {comm} in {data}")
    t0 = min(a for a, _ in active_iv)
    t1 = max(b for _, b in active_iv)
    events = sorted([(a, 1, 0) for a, _ in active_iv] + [(b, -1, 0) for _, b in active_iv] +
                    [(a, 0, 1) for a, _ in running_iv] + [(b, 0, -1) for _, b in running_iv])
    active = running = 0
    last = t0
    used = waits = serial = parallel = seg_cpu = 0.0
    seg_start = t0
    segments = []
    for t, da, dr in events:
        dt = t - last
        used += min(n, active) * dt
        if active == 0:
            waits += dt
        elif active < n:
            serial += running * dt
            seg_cpu += running * dt
        else:
            parallel += running * dt
        was_serial = active < n
        active += da
        running += dr
        last = t
        if was_serial and active >= n:
            segments.append((seg_start - t0, t - seg_start, seg_cpu))
            seg_cpu = 0.0
        if not was_serial and active < n:
            seg_start = t
    if active < n:
        segments.append((seg_start - t0, last - seg_start, seg_cpu))
    span = t1 - t0
    print(f"span {span:.3f} s; {n} x span = {n * span:.3f} core-s; used (running or runnable) {used:.3f}; "
          f"idle {n * span - used:.3f} core-s = {(n * span - used) / (n * span):.1%}")
    for name, c in per.items():
        print(f"  {name:28s} running {c['running']:.3f}  runnable {c['runnable']:.3f}  sleeping {c['sleeping']:.3f}")
    wall = waits + serial + parallel / n
    print(f"  idle-machine model: serial CPU {serial:.3f} s, parallel CPU {parallel:.3f} s, waits {waits:.3f} s "
          f"-> wall {wall:.3f} s, utilisation {(serial + parallel) / (n * wall):.1%}")
    if serial_ms is not None:
        for at, d, cpu in segments:
            if cpu * 1e3 > serial_ms:
                print(f"  serial at +{at * 1e3:7.1f} ms: {d * 1e3:6.1f} ms wall, {cpu * 1e3:6.1f} ms CPU")


if __name__ == "__main__":
    main()
