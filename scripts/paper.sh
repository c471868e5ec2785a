#!/usr/bin/env bash
# The main job: the paper's experiments on the CMU data, set-up included.
#   scripts/paper.sh [--data DIR] [--out DIR] [--threads N] [--no-figures] [--no-table]
# Writes DIR/paper.h5 (the store), DIR/figures/*.png and DIR/summary.md (default DIR: out/paper).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec build/pipelines/gaitflow paper "$@"
