#!/usr/bin/env bash
# Submits a bake of IN split into N shards: the prepare job (the unwrap, once), then one job array
# per round of the form-factor pass, each after the one before (--dependency=afterok), then the
# merge; prints the merge's job id.
#   BAKE=/shared/bin/bake tools/slurm/submit.sh level.gltf /shared/baked/level 16 --sky 1,1,1
# IN, OUT and $BAKE must be on storage every node sees. Extra flags go to every shard and the
# merge alike (they must agree: the merge checks it). Extra sbatch options: $SBATCH_FLAGS. The jobs'
# logs (bake-prepare-JOB.out, bake-round-R-JOB_I.out, bake-merge-JOB.out) go to the folder it is
# run from. A shard killed by a signal is run again alone (tools/slurm/bake.sbatch).
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: $0 IN OUT N [bake flags...]" >&2
  exit 2
fi
in=$(realpath "$1") out=$(realpath -m "$2") n=$3
shift 3
here=$(dirname "$(realpath "$0")")
bake=${BAKE:-bake}
export BAKE=$bake
rounds=$("$bake" "$in" --out "$out" --shard-rounds "$@")
mkdir -p "$out"
# shellcheck disable=SC2086
id=$(sbatch --parsable ${SBATCH_FLAGS:-} --job-name=bake-prepare --output="bake-prepare-%j.out" \
  "$here/bake.sbatch" "$in" "$out" "$n" prepare "$@")
dep=(--dependency="afterok:${id%%;*}")
for ((r = 0; r < rounds; r++)); do
  # shellcheck disable=SC2086
  id=$(sbatch --parsable ${SBATCH_FLAGS:-} "${dep[@]}" --array="1-$n" --job-name="bake-round-$r" \
    --output="bake-round-$r-%A_%a.out" "$here/bake.sbatch" "$in" "$out" "$n" "$r" "$@")
  dep=(--dependency="afterok:${id%%;*}")
done
# shellcheck disable=SC2086
id=$(sbatch --parsable ${SBATCH_FLAGS:-} "${dep[@]}" --job-name=bake-merge --output="bake-merge-%j.out" \
  "$here/bake.sbatch" "$in" "$out" "$n" merge "$@")
echo "${id%%;*}"
