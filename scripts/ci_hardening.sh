#!/usr/bin/env bash
# The hardening CI step (issues 9, 15), run by .ci/run after the README's test command:
#   scripts/ci_hardening.sh
# One sanitizer tree, built once: clang with ASan + UBSan (-O1; any UB or leak fails) and
# libFuzzer's coverage instrumentation. It runs the test suite (less the slow end-to-end tests,
# which the README's test command has just run), then each libFuzzer target: a replay of its whole
# seed corpus and a 5-second smoke run. Without clang (not installable), a gcc ASan + UBSan tree
# runs the suite and the fuzz runs are skipped with a message.
# Suppressions are scoped to third-party code: scripts/lsan.supp (libhdf5's own metadata-cache
# leak on corrupt files), scripts/ubsan.supp (oneTBB headers; see that file).
set -euo pipefail
cd "$(dirname "$0")/.."
# The frame-pointer unwinder on malloc (ASan's default, fast): the suite passes with it, and the
# slow unwinder made ASan's malloc 15-60% of the tests' CPU (test_identify 2.41 s against 6.46 s
# user, test_model 18.7 against 22.2). Only the store fuzzer needs the slow one (below): its
# suppression names a libhdf5 frame, and libhdf5 has no frame pointers.
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/scripts/lsan.supp:print_suppressions=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1:suppressions=$PWD/scripts/ubsan.supp}
# Sub-step times go to $GAITFLOW_CI_STEP_LOG when set (.ci/run prints them).
substep() {  # substep NAME COMMAND...
  local name=$1 t0=$SECONDS
  shift
  "$@"
  [[ -n ${GAITFLOW_CI_STEP_LOG:-} ]] && printf '%-26s %5d s\n' "$name" $((SECONDS - t0)) >>"$GAITFLOW_CI_STEP_LOG"
  return 0
}
# The slow end-to-end tests run once, in the plain build: the Chromium/matplotlib report and plot
# tests (their time is Python's), the install test (a CMake project of its own), the kill -9
# and SIGINT loops and the store race loop (their time is sleeps and process starts), the float-vs-double
# accuracy run on the whole paper set (54 s under ASan; the float kernel and all-pairs unit tests of
# test_precision stay), the paper-set comparison of the fast and reference subsequence scorings
# (67 s under ASan, the last test to end; the 288 random-data cases of test_scoring stay), the
# two kernels' paper-set comparisons with the reference kernel (20 s each under ASan; their
# random-shape cases, every b, D and boundary, stay), `gaitflow paper` end to end (34 s; each of
# its commands has its own CLI tests that stay), the byte comparison of two paper-set ingests at
# 1 and 2 threads (26 s; a determinism check, not a memory one; ingest's own tests stay), and
# the Python package's
# tests and the pandas check of the CSV export (the sanitizer trees do not build the Python module:
# GAITFLOW_SANITIZE/GAITFLOW_FUZZ turn GAITFLOW_PYTHON off), and the open-set statistics script's
# check (scripts/openset_stats.py on an `openset --queries-csv` of the paper set: 23 s under ASan,
# its Python the most of it; the CSV's C++ has a test of its own in test_identify). Their code paths are
# covered under the sanitizers by the unit and CLI tests that stay.
slow_tests='^outputs_pandas$|^openset_stats$|^test_(report|plot|install|kill|mpi|python):|^test_integrity:a command racing|^test_sweep:(kill -9|SIGINT stops)|^test_precision:float on the paper set|^test_scoring:Fast subsequence scoring equals the reference bitwise on the paper set|^test_dsi:Fast kernels equal the reference on the paper set|^test_dsi_pair:dsi_distance_both equals the reference on the paper set|^test_query:gaitflow paper runs the experiments end to end|^test_query:Open set on the paper set|^test_ingest:Ingest gives the same store bytes for --threads 1 and --threads 2|^test_identify:Honest protocols on the paper set'
targets=(gaitflow)
for f in tests/test_*.cpp; do
  t=$(basename "$f" .cpp)
  [[ $t =~ ^test_(report|plot|install|kill|mpi)$ ]] || targets+=("$t")
done

clang_ok=1
for p in clang libclang-rt-14-dev; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    sudo_cmd=()
    [[ $(id -u) -ne 0 ]] && sudo_cmd=(sudo)
    { "${sudo_cmd[@]}" apt-get update -qq &&
      DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends \
        clang libclang-rt-14-dev; } || clang_ok=0
    break
  fi
done
((clang_ok)) && command -v clang++ >/dev/null || clang_ok=0

# Ninja for a new tree (scripts/setup.sh installs it): with the Makefile generator the targets
# named below were built one after another (its top level is .NOTPARALLEL), so the 30 one-file
# test executables never used the second core. A tree configured before keeps its generator.
gen=()
command -v ninja >/dev/null || echo "ci: ninja not found: the sanitizer tree builds its targets one at a time"
if ((clang_ok)); then
  tree=build-fuzz  # scripts/fuzz.sh's default tree: it finds the targets built and does not rebuild
  command -v ninja >/dev/null && [[ ! -f $tree/CMakeCache.txt ]] && gen=(-G Ninja)
  CC=clang CXX=clang++ cmake "${gen[@]}" -S . -B "$tree" -DGAITFLOW_FUZZ=ON -DGAITFLOW_BUILD_TESTS=ON \
    -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS_RELEASE=-O1 -g1 -DNDEBUG" \
    -DGAITFLOW_GLUE_OPTIONS=-O0 >/dev/null
  targets+=(fuzz_all)
else
  echo "ci: clang/libFuzzer not installable here: gcc sanitizer tree, fuzz runs skipped"
  tree=build-asan
  command -v ninja >/dev/null && [[ ! -f $tree/CMakeCache.txt ]] && gen=(-G Ninja)
  cmake "${gen[@]}" -S . -B "$tree" -DGAITFLOW_SANITIZE=ON -DCMAKE_BUILD_TYPE=Release \
    "-DCMAKE_CXX_FLAGS_RELEASE=-O1 -g1 -DNDEBUG" >/dev/null
fi
substep "sanitizer build" cmake --build "$tree" -j"$(nproc)" --target "${targets[@]}"
substep "sanitizer tests" ctest --test-dir "$tree" --output-on-failure -j2 -E "$slow_tests|_NOT_BUILT"
if ((clang_ok)); then
  # -timeout=10 in CI (the local runs use 1 s): a 1 s limit trips on a busy 2-core machine for
  # inputs that take 13 ms alone (seen with c3d and store); real hangs still fail.
  for t in amc asf bvh c3d grid; do substep "fuzz $t" env FUZZ_ARGS=-timeout=10 scripts/fuzz.sh "$t" 5; done
  # fuzz_store: replay of its seed stores only. Mutating stores finds bugs inside Debian 12's
  # libhdf5 1.10.8 itself within seconds (a hang and an out-of-bounds memcpy in its global-heap
  # code H5HG_*, not fixable in gaitflow), which would fail every run; fuzz it locally with
  # `scripts/fuzz.sh store SECONDS`.
  substep "fuzz store (replay)" env FUZZ_ARGS=-runs=0 ASAN_OPTIONS="$ASAN_OPTIONS:fast_unwind_on_malloc=0" scripts/fuzz.sh store 30
fi
