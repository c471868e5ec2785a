#!/bin/sh
# The streamed commands at scale (issue 19, docs/scaling.md "Memory of the sync command"):
# `gaitflow augment` of N cycles, then `gaitflow sync` of them, each under /usr/bin/time -v; prints
# each command's wall time, CPU seconds (user + system) and peak RSS, and the load average before
# and after, and with --json FILE writes them as JSON.
#   bench/stream_sync.sh --paper paper.h5 --cycles 100000 --scratch /work/scratch -- --median sampled --threads 2
# Arguments after `--` go to `sync` (default: --median sampled --threads 2). The scratch directory
# holds the augmented store (about 3 GB at N = 100,000) and the streamed sync's temp files (X: 1.4 GB
# at F = 174, b = 10); it is kept (give --clean to remove the store afterwards).
# GAITFLOW_BIN overrides build/pipelines/gaitflow.
set -e
B=${GAITFLOW_BIN:-build/pipelines/gaitflow}
PAPER=paper.h5 N=20000 SCRATCH=${TMPDIR:-/tmp} JSON= CLEAN= SEED=1
while [ $# -gt 0 ]; do
  case $1 in
    --paper) PAPER=$2; shift 2 ;;
    --cycles) N=$2; shift 2 ;;
    --scratch) SCRATCH=$2; shift 2 ;;
    --seed) SEED=$2; shift 2 ;;
    --json) JSON=$2; shift 2 ;;
    --clean) CLEAN=1; shift ;;
    --) shift; break ;;
    *) echo "usage: $0 [--paper STORE] [--cycles N] [--scratch DIR] [--seed S] [--json FILE] [--clean] [-- SYNC ARGS]" >&2
       exit 2 ;;
  esac
done
[ $# -gt 0 ] || set -- --median sampled --threads 2
mkdir -p "$SCRATCH"
STORE=$SCRATCH/stream_sync_$N.h5
T=$SCRATCH/stream_sync_$$.time
rm -rf "$STORE" "$STORE.parts" "$STORE.lock"

# Runs one command under /usr/bin/time -v; sets WALL, CPU, RSS (MB) and LOAD0/LOAD1.
measure() {
  LOAD0=$(cut -d' ' -f1 /proc/loadavg)
  /usr/bin/time -v -o "$T" "$@" --progress none
  LOAD1=$(cut -d' ' -f1 /proc/loadavg)
  WALL=$(awk -F': ' '/Elapsed \(wall clock\)/ {n = split($2, p, ":"); s = 0; for (i = 1; i <= n; i++) s = s * 60 + p[i]; print s}' "$T")
  CPU=$(awk -F': ' '/User time/ {u = $2} /System time/ {s = $2} END {printf "%.1f", u + s}' "$T")
  RSS=$(awk -F': ' '/Maximum resident set size/ {printf "%.1f", $2 / 1024}' "$T")
}

measure "$B" augment --store "$PAPER" --cycles "$N" --seed "$SEED" --out "$STORE" --threads 2
A_WALL=$WALL A_CPU=$CPU A_RSS=$RSS A_L0=$LOAD0 A_L1=$LOAD1
A_DISK=$(du -smc "$STORE" "$STORE.parts" 2>/dev/null | tail -1 | cut -f1)
echo "augment N=$N: $A_WALL s wall, $A_CPU CPU-s, peak RSS $A_RSS MB, store $A_DISK MiB (load $A_L0 -> $A_L1)"
measure "$B" sync --store "$STORE" "$@"
echo "sync    N=$N: $WALL s wall, $CPU CPU-s, peak RSS $RSS MB (load $LOAD0 -> $LOAD1; sync $*)"
rm -f "$T"
if [ -n "$JSON" ]; then  # bench/bench_json.hpp's layout, for scripts/bench_tables.py
  COMMIT=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
  CPU_NAME=$(awk -F': ' '/model name/ {print $2; exit}' /proc/cpuinfo | cut -d' ' -f1-2)
  OK=$(awk -v a="$A_RSS" -v s="$RSS" 'BEGIN {print (a < 1024 && s < 1024) ? "yes" : "no"}')
  cat >"$JSON" <<EOF
{"bench": "stream_sync.sh", "commit": "$COMMIT", "date": "$(date -u +%Y-%m-%dT%H:%M:%SZ)",
 "machine": {"cpu": "$CPU_NAME", "cores": $(nproc)},
 "params": {"N": $N, "seed": $SEED, "sync": "$*"},
 "results": [
  {"command": "augment", "wall_s": $A_WALL, "cpu_s": $A_CPU, "peak_rss_mb": $A_RSS, "store_mib": $A_DISK, "load_before": $A_L0, "load_after": $A_L1},
  {"command": "sync", "wall_s": $WALL, "cpu_s": $CPU, "peak_rss_mb": $RSS, "load_before": $LOAD0, "load_after": $LOAD1}
 ],
 "checks": "peak RSS of each command < 1024 MB: $OK"}
EOF
fi
[ -z "$CLEAN" ] || rm -rf "$STORE" "$STORE.parts" "$STORE.lock"
