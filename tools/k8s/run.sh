#!/usr/bin/env bash
# A split bake on Kubernetes: one Indexed Job per round (tools/k8s/bake-round.yaml), each applied
# once the round before is complete, then the merge Job. Not tested here (no cluster on this
# machine); the Slurm scripts beside it are (tests/slurm.rs).
#   IMAGE=registry/bake:0.1 CLAIM=bake-work INPUT=/work/level.gltf OUT=/work/baked SHARDS=16 \
#     FLAGS="--sky 1,1,1" tools/k8s/run.sh
set -euo pipefail
here=$(dirname "$(realpath "$0")")
: "${IMAGE:?} ${CLAIM:?} ${INPUT:?} ${OUT:?} ${SHARDS:?}"
export IMAGE CLAIM INPUT OUT SHARDS FLAGS=${FLAGS:-}
rounds=$(bake "$INPUT" --shard-rounds $FLAGS)
doc() { csplit -s -f /tmp/bake-k8s- "$here/bake-round.yaml" '/^---$/' && cat "/tmp/bake-k8s-0$1"; }
for ((r = 0; r < rounds; r++)); do
  export ROUND=$r
  doc 0 | envsubst '$ROUND $SHARDS $IMAGE $INPUT $OUT $FLAGS $CLAIM' | kubectl apply -f -
  kubectl wait --for=condition=complete --timeout=24h "job/bake-round-$r"
done
doc 1 | sed 1d | envsubst '$SHARDS $IMAGE $INPUT $OUT $FLAGS $CLAIM' | kubectl apply -f -
kubectl wait --for=condition=complete --timeout=24h job/bake-merge
