#!/usr/bin/env bash
# One round of a split bake as a Slurm job array, or its merge (tools/slurm/submit.sh chains them):
#   sbatch --array=1-N tools/slurm/bake.sbatch IN OUT N ROUND [bake flags...]   # task I: shard I/N
#   sbatch tools/slurm/bake.sbatch IN OUT N merge [bake flags...]
# IN and OUT must be on storage every node sees; $BAKE (default: bake on PATH) is the binary.
#SBATCH --job-name=bake
#SBATCH --ntasks=1
set -euo pipefail
in=$1 out=$2 n=$3 round=$4
shift 4
bake=${BAKE:-bake}
if [ "$round" = merge ]; then
  exec "$bake" "$in" --out "$out" --merge "$@"
fi
: "${SLURM_ARRAY_TASK_ID:?submit a round as a job array: sbatch --array=1-$n}"
exec "$bake" "$in" --out "$out" --shard "$SLURM_ARRAY_TASK_ID/$n" --round "$round" "$@"
