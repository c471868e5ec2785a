#!/bin/sh
# One run of the distributed-efficiency measurements of docs/scaling.md ("Distributed runs"), to be
# timed in paired, alternating runs, e.g.
#   for i in 1 2 3; do for m in t2 mpi2; do /usr/bin/time -f "$m %e s" bench/mpi_efficiency.sh sweep $m /tmp/s_$m; done; done
#   for i in 1 2 3; do for m in t2 mpi2; do /usr/bin/time -f "$m %e s" bench/mpi_efficiency.sh sync $m /tmp/big.h5; done; done
# WHAT: sweep (the 96-point grid of docs/mpi.md on a fresh copy of PAPER) or sync (sync --force of
# STORE, e.g. `gaitflow augment --store paper.h5 --cycles 2000 --seed 1 --out big.h5`).
# MODE: mpi2 (2 ranks x 1 thread), mpi2nb (the same, --bind-to none), t2 (1 process x 2 threads).
# ARG: sweep: a scratch directory (replaced); sync: the store. GAITFLOW_BIN, PAPER override the defaults.
set -e
WHAT=$1 MODE=$2 ARG=$3
B=${GAITFLOW_BIN:-build/pipelines/gaitflow}
MPI="env OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun --oversubscribe --mca btl self,vader,tcp --mca btl_tcp_if_include lo --mca oob_tcp_if_include lo -np 2"
case $MODE in
  mpi2) RUN="$MPI $B" T=1 ;;
  mpi2nb) RUN="$MPI --bind-to none $B" T=1 ;;
  t2) RUN=$B T=2 ;;
  *) echo "mode: mpi2, mpi2nb or t2" >&2; exit 2 ;;
esac
case $WHAT in
  sweep)
    P=${PAPER:-paper.h5}
    rm -rf "$ARG" && mkdir -p "$ARG" && cp -r "$P" "$P.parts" "$ARG/"
    exec $RUN sweep --store "$ARG/$(basename "$P")" --grid 'mu=0,0.02,0.05,0.1 D=20,40 alpha=0,1,4 d=5,10 covariance=pca,action' \
      --protocol fullcycle --threads $T --progress none ;;
  sync) exec $RUN sync --store "$ARG" --threads $T --force --progress none ;;
  *) echo "what: sweep or sync" >&2; exit 2 ;;
esac
