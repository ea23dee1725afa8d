#!/usr/bin/env bash
# Same input, same output across a code change: bakes a set of scenes with the `bake` of git
# revision REV (default: HEAD) and with the working tree's, and compares every output file byte
# for byte; report.json is compared without what a run cannot repeat (timings, memory peaks, the cache, the
# input's path). Prints one line per scene and exits non-zero on any difference.
#
#   tools/same_output.sh [REV] [--all]    # --all: every scene of ../shared/scenes that bakes
#
# The scenes bake at --quality draft (under --sky 1 when they hold no light): a restructuring that
# changes nothing changes nothing at any quality.
set -euo pipefail
cd "$(dirname "$0")/.."
rev=HEAD
all=0
for a in "$@"; do
  case "$a" in
    --all) all=1 ;;
    *) rev="$a" ;;
  esac
done
work=$(mktemp -d)
trap 'git worktree remove --force "$work/tree" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
git worktree add --detach -q "$work/tree" "$rev"
echo "building $rev and the working tree" >&2
# The revision builds into target/same-output (kept, so the next comparison rebuilds little).
(cd "$work/tree" && CARGO_TARGET_DIR="$OLDPWD/target/same-output" cargo build --release -q --bin bake)
old=target/same-output/release/bake
cargo build --release -q --bin bake
new=target/release/bake
if [ "$all" = 1 ]; then
  mapfile -t scenes < <(find ../shared/scenes \( -name '*.gltf' -o -name '*.glb' \) | sort)
else
  scenes=(fixtures/cornell_box/CornellBox.glb
    ../shared/scenes/khronos_EmissiveStrengthTest_glTF/EmissiveStrengthTest.gltf
    ../shared/scenes/khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf
    ../shared/scenes/khronos_BoxTextured_glTF/BoxTextured.gltf
    ../shared/scenes/dust_room/room.glb
    ../shared/scenes/gltftransform_ShapeCollection/ShapeCollection.glb
    ../shared/scenes/calinou_pandora/pandora.gltf)
fi
strip='import json,sys
r=json.load(open(sys.argv[1]))
for k in ("timings","stage_peak_mib","peak_memory_mib","input","cache"): r.pop(k,None)
r.get("plan",{})["effects"]=[e for e in r.get("plan",{}).get("effects",[]) if e.get("name")!="cache"]
print(json.dumps(r,sort_keys=True))'
bad=0
for s in "${scenes[@]}"; do
  for side in old new; do
    exe=$old; [ "$side" = new ] && exe=$new
    rc=0
    "$exe" "$s" --quality draft --quiet --out "$work/$side" >/dev/null 2>&1 || rc=$?
    if [ "$rc" = 3 ]; then
      rc=0
      "$exe" "$s" --quality draft --quiet --sky 1 --out "$work/$side" >/dev/null 2>&1 || rc=$?
    fi
    echo "$rc" > "$work/$side.rc"
  done
  if ! cmp -s "$work/old.rc" "$work/new.rc"; then
    echo "DIFFERENT exit codes: $s"; bad=1; continue
  fi
  [ -d "$work/new" ] || { echo "same (refused): $s"; continue; }
  # The bake cache (.cache/) is not output: it holds the bake's own state and the input's path.
  diff_files=$(cd "$work/new" && find . -type f ! -name report.json ! -path './.cache/*' | sort | while read -r f; do cmp -s "$f" "$work/old/$f" || echo "$f"; done)
  if ! cmp -s <(cd "$work/old" && find . -type f ! -path './.cache/*' | sort) <(cd "$work/new" && find . -type f ! -path './.cache/*' | sort); then
    diff_files="(the file lists differ) $diff_files"
  fi
  if [ -n "$diff_files" ] || ! cmp -s <(python3 -c "$strip" "$work/old/report.json") <(python3 -c "$strip" "$work/new/report.json"); then
    if [ -n "$diff_files" ]; then
      n=$(printf '%s\n' "$diff_files" | wc -l)
      what="$n file(s): $(printf '%s\n' "$diff_files" | head -3 | tr '\n' ' ')"
    else
      what="report.json"
    fi
    echo "DIFFERENT: $s: $what"; bad=1
  else
    echo "same: $s"
  fi
  rm -rf "$work/old" "$work/new"
done
exit $bad
