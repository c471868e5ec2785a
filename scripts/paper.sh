#!/usr/bin/env bash
# The main job: the paper's experiments on the CMU data (set-up included).
#   scripts/paper.sh [--data DIR] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
data=() out=out/paper
while (($#)); do
  case $1 in
    --data) data=(--data "$2"); shift 2 ;;
    --out) out=$2; shift 2 ;;
    *) echo "usage: scripts/paper.sh [--data DIR] [--out DIR]" >&2; exit 2 ;;
  esac
done
mkdir -p "$out"
gf=build/pipelines/gaitflow
$gf ingest --store "$out/paper.h5" --trials paper "${data[@]}"
$gf info "$out/paper.h5"
