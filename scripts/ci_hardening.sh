#!/usr/bin/env bash
# The hardening CI step (issue 9), run by .ci/run after the README's test command:
#   scripts/ci_hardening.sh
# Measured on a 2-core machine of CI's kind while other jobs ran on it: 38 min; alone about half.
set -euo pipefail
cd "$(dirname "$0")/.."

# Hardening (issue 9): the test suite again under ASan + UBSan (gcc, -O1; any UB or leak fails
# the test), then a 30-second smoke run of each libFuzzer target (clang, installed if missing).
# Suppressions are scoped to third-party code: scripts/lsan.supp (libhdf5's own metadata-cache
# leak on corrupt files), scripts/ubsan.supp (oneTBB headers; see that file).
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:fast_unwind_on_malloc=0}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/scripts/lsan.supp:print_suppressions=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1:suppressions=$PWD/scripts/ubsan.supp}
cmake -S . -B build-asan -DGAITFLOW_SANITIZE=ON -DCMAKE_BUILD_TYPE=Release \
  "-DCMAKE_CXX_FLAGS_RELEASE=-O1 -g1 -DNDEBUG" >/dev/null
cmake --build build-asan -j"$(nproc)"
ctest --test-dir build-asan --output-on-failure -j2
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
if ((clang_ok)) && command -v clang++ >/dev/null; then
  # -timeout=10 in CI (the local runs use 1 s): a 1 s limit trips on a busy 2-core machine for
  # inputs that take 13 ms alone (seen with c3d and store); real hangs still fail.
  for t in amc asf bvh c3d grid; do FUZZ_ARGS=-timeout=10 scripts/fuzz.sh "$t" 30; done
  # fuzz_store: replay of its seed stores only. Mutating stores finds bugs inside Debian 12's
  # libhdf5 1.10.8 itself within seconds (a hang and an out-of-bounds memcpy in its global-heap
  # code H5HG_*, not fixable in gaitflow), which would fail every run; fuzz it locally with
  # `scripts/fuzz.sh store SECONDS`.
  FUZZ_ARGS=-runs=0 scripts/fuzz.sh store 30
else
  echo "ci: clang/libFuzzer not installable here: fuzz smoke runs skipped"
fi
