#!/usr/bin/env bash
# Runs one libFuzzer target (fuzz/) for SECONDS, seeded from the real CMU files.
#   scripts/fuzz.sh TARGET SECONDS     TARGET: amc | asf | bvh | c3d | store | grid (or fuzz_amc ...)
# Environment:
#   GAITFLOW_DATA        the CMU data (default: ../shared/data/cmu beside the project)
#   GAITFLOW_FUZZ_BUILD  the fuzz build dir (default: build-fuzz; configured with clang and
#                        built here when the target is missing)
#   FUZZ_JOBS            libFuzzer -jobs/-workers (default 1: one process)
#   FUZZ_ARGS            extra libFuzzer flags
# Seeds go to $GAITFLOW_FUZZ_BUILD/corpus/TARGET (the corpus grows there between runs), findings
# (crash-*, timeout-*, leak-*, oom-*) to $GAITFLOW_FUZZ_BUILD/findings/TARGET/. Exit status:
# 0 = nothing found, 1 = libFuzzer found something (see the findings dir), 2 = usage/set-up.
# AMC/BVH seeds are the first ~20 kB of real files (BVH: the Frames: count rewritten to the rows
# kept), C3D seeds the header, parameters and first 10 frames (header's last frame rewritten),
# store seeds small stores written by the real StoreWriter.
set -euo pipefail
cd "$(dirname "$0")/.."
if (($# != 2)); then
  sed -n '2,16p' "$0" >&2
  exit 2
fi
target=${1#fuzz_}
seconds=$2
case $target in
  amc | asf | bvh | c3d | store | grid) ;;
  *) echo "fuzz.sh: unknown target '$1' (amc, asf, bvh, c3d, store, grid)" >&2; exit 2 ;;
esac
[[ $seconds =~ ^[0-9]+$ ]] || { echo "fuzz.sh: SECONDS must be a whole number" >&2; exit 2; }

build=${GAITFLOW_FUZZ_BUILD:-build-fuzz}
data=${GAITFLOW_DATA:-../shared/data/cmu}
[[ -d $data ]] || { echo "fuzz.sh: no CMU data at '$data' (set GAITFLOW_DATA)" >&2; exit 2; }
data=$(cd "$data" && pwd)
export GAITFLOW_DATA=$data
bin=$build/fuzz/fuzz_$target
if [[ ! -x $bin ]]; then
  command -v clang++ >/dev/null || { echo "fuzz.sh: clang++ not found (apt-get install clang libclang-rt-14-dev)" >&2; exit 2; }
  CC=clang CXX=clang++ cmake -S . -B "$build" -DGAITFLOW_FUZZ=ON -DGAITFLOW_BUILD_TESTS=OFF \
    -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE=-O1 >/dev/null
  cmake --build "$build" --target "fuzz_$target" -j"$(nproc)"
fi

corpus=$build/corpus/$target
findings=$build/findings/$target
mkdir -p "$corpus" "$findings"

# Truncates a text file to its first ~20 kB, cut at a line end.
head_text() { head -c 20000 "$1" | sed '$d'; }

seed_count=$(find "$corpus" -type f | wc -l)
if ((seed_count == 0)); then
  case $target in
    amc)
      for f in $(find "$data/asfamc" -name '*.amc' | sort | head -n 40); do head_text "$f" >"$corpus/$(basename "$f")"; done ;;
    asf)
      for f in $(find "$data/asfamc" -name '*.asf' | sort); do cp "$f" "$corpus/"; done ;;
    bvh)
      for f in $(find "$data/bvh" -name '*.bvh' | sort | head -n 20); do
        # Keep the hierarchy and the first rows that fit in ~20 kB; fix the Frames: count.
        python3 - "$f" "$corpus/$(basename "$f")" <<'PY'
import sys
text = open(sys.argv[1], newline='').read()
head, sep, motion = text.partition("MOTION")
lines = motion.splitlines(keepends=True)
# lines[0] = rest of the MOTION line, [1] Frames:, [2] Frame Time:, then rows
budget = max(20000 - len(head), 2000)
rows, size = [], 0
for row in lines[3:]:
    if size + len(row) > budget and len(rows) >= 3: break
    rows.append(row); size += len(row)
nl = "\r\n" if lines[1].endswith("\r\n") else "\n"
open(sys.argv[2], "w", newline='').write(head + sep + lines[0] + "Frames: %d%s" % (len(rows), nl) + lines[2] + "".join(rows))
PY
      done ;;
    c3d)
      for f in $(find "$data/c3d" -name '*.c3d' | sort); do
        python3 - "$f" "$corpus/$(basename "$f")" <<'PY'
import struct, sys
b = bytearray(open(sys.argv[1], "rb").read())
ps = (b[0] - 1) * 512
if b[ps + 3] == 86:  # big-endian: keep as it is, truncated
    open(sys.argv[2], "wb").write(b[:32768]); sys.exit()
points, analog, first = struct.unpack_from("<HHH", b, 2)
scale, = struct.unpack_from("<f", b, 12)
start, = struct.unpack_from("<H", b, 16)
word = 4 if scale < 0 else 2
n = 10
struct.pack_into("<H", b, 8, first + n - 1)
open(sys.argv[2], "wb").write(b[:(start - 1) * 512 + n * (4 * points + analog) * word])
PY
      done ;;
    store)
      GAITFLOW_FUZZ_STORE_SEED=$corpus "$bin"
      rm -f "$corpus"/*.lock ;;
    grid)  # the grids of the README, the tests and the issue
      i=0
      for g in 'mu=0,0.02,0.05,0.1 D=20,40 alpha=0,1,4 d=5,10 covariance=pca,action' \
               'b=6:12:2 d=5,10' 'mu=0:0.1:0.01' 'alpha=0:19.9:0.1' 'F=100,150,200 boundary=cyclic,clamp' \
               'pca_scope=global,fold holdout=cycle,trial' 'μ=0.05 D=25' 'mu=1e-3,2.5E-2 D=0:100:25'; do
        printf '%s' "$g" >"$corpus/grid_$((i++))"
      done ;;
  esac
fi

case $target in
  amc | bvh) max_len=24000 ;;
  asf) max_len=16384 ;;
  c3d) max_len=32768 ;;
  store) max_len=16384 ;;
  grid) max_len=512 ;;
esac
jobs=${FUZZ_JOBS:-1}
echo "fuzz.sh: $bin for ${seconds}s, corpus $corpus ($(find "$corpus" -type f | wc -l) files), findings $findings"

# LSan: libhdf5 leaks inside its metadata cache on corrupt files; see scripts/lsan.supp.
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/scripts/lsan.supp:print_suppressions=0}
# libhdf5 has no frame pointers: the slow unwinder is needed for the suppression to match.
[[ $target == store ]] && export ASAN_OPTIONS=${ASAN_OPTIONS:-fast_unwind_on_malloc=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1:suppressions=$PWD/scripts/ubsan.supp}
args=(-max_total_time="$seconds" -max_len="$max_len" -timeout=1 -rss_limit_mb=2048
      -artifact_prefix="$findings/" -print_final_stats=1)
((jobs > 1)) && args+=(-jobs="$jobs" -workers="$jobs")
# shellcheck disable=SC2086
exec "$bin" "${args[@]}" ${FUZZ_ARGS:-} "$corpus"
