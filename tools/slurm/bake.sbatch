#!/usr/bin/env bash
# One job of a split bake (tools/slurm/submit.sh chains them): the prepare job, one round as a
# job array, or the merge:
#   sbatch tools/slurm/bake.sbatch IN OUT N prepare [bake flags...]
#   sbatch --array=1-N tools/slurm/bake.sbatch IN OUT N ROUND [bake flags...]   # task I: shard I/N
#   sbatch tools/slurm/bake.sbatch IN OUT N merge [bake flags...]
# IN and OUT must be on storage every node sees; $BAKE (default: bake on PATH) is the binary.
# A bake killed by a signal (the OOM killer, a preempted process) is run again in place, up to
# $BAKE_TRIES times in all (default 3): its shard alone, since every shard is written whole or
# not at all. A bake that fails on its own (bad input, a missing shard) is not.
#SBATCH --job-name=bake
#SBATCH --ntasks=1
#SBATCH --requeue
set -euo pipefail
in=$1 out=$2 n=$3 round=$4
shift 4
bake=${BAKE:-bake}
tries=${BAKE_TRIES:-3}
again() {
  local t rc
  for ((t = 1; ; t++)); do
    "$@" && return 0
    rc=$?
    if [ "$rc" -le 128 ] || [ "$t" -ge "$tries" ]; then
      return "$rc"
    fi
    echo "bake was killed (exit $rc): running it again, try $((t + 1)) of $tries" >&2
  done
}
case "$round" in
  prepare) again "$bake" "$in" --out "$out" --shard-prepare "$@" ;;
  merge) again "$bake" "$in" --out "$out" --merge "$@" ;;
  *)
    : "${SLURM_ARRAY_TASK_ID:?submit a round as a job array: sbatch --array=1-$n}"
    again "$bake" "$in" --out "$out" --shard "$SLURM_ARRAY_TASK_ID/$n" --round "$round" "$@"
    ;;
esac
