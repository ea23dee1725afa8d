#!/usr/bin/env bash
# A split bake on Kubernetes: the prepare Job, then one Indexed Job per round
# (tools/k8s/bake-round.yaml), each applied once the one before is complete, then the merge Job. Not tested here (no cluster on this
# machine); the Slurm scripts beside it are (tests/slurm.rs).
#   IMAGE=registry/bake:0.1 CLAIM=bake-work INPUT=/work/level.gltf OUT=/work/baked SHARDS=16 \
#     FLAGS="--sky 1,1,1" tools/k8s/run.sh
set -euo pipefail
here=$(dirname "$(realpath "$0")")
: "${IMAGE:?} ${CLAIM:?} ${INPUT:?} ${OUT:?} ${SHARDS:?}"
export IMAGE CLAIM INPUT OUT SHARDS FLAGS=${FLAGS:-}
rounds=$(bake "$INPUT" --shard-rounds $FLAGS)
# The manifest's documents: 0 the prepare Job, 1 a round, 2 the merge (each after the first
# starts with its --- line).
doc() { csplit -s -f /tmp/bake-k8s- "$here/bake-round.yaml" '/^---$/' '{*}' && sed '/^---$/d' "/tmp/bake-k8s-0$1"; }
doc 0 | envsubst '$SHARDS $IMAGE $INPUT $OUT $FLAGS $CLAIM' | kubectl apply -f -
kubectl wait --for=condition=complete --timeout=24h job/bake-prepare
for ((r = 0; r < rounds; r++)); do
  export ROUND=$r
  doc 1 | envsubst '$ROUND $SHARDS $IMAGE $INPUT $OUT $FLAGS $CLAIM' | kubectl apply -f -
  kubectl wait --for=condition=complete --timeout=24h "job/bake-round-$r"
done
doc 2 | envsubst '$SHARDS $IMAGE $INPUT $OUT $FLAGS $CLAIM' | kubectl apply -f -
kubectl wait --for=condition=complete --timeout=24h job/bake-merge
