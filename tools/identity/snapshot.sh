#!/usr/bin/env bash
# Byte-identity snapshot: bake a fixed set of scenes with every output mode and
# print one "sha256  file" line per output, so two builds of Kiln can be compared
# (`diff <(snapshot.sh old-kiln) <(snapshot.sh new-kiln)`). Used to prove that a
# refactor changes no output. Volatile fields (timings, Mrays/s) are removed from the
# bake.json manifests before hashing; everything else is hashed as written.
#
#   tools/identity/snapshot.sh KILN_BINARY [SHARED_ASSETS_DIR] > hashes.txt
#
# The normal-map runs use the Khronos/Damaged Helmet models from ../shared/assets
# when they are there (not needed by the test suite). Outputs stay in
# /tmp/kiln-identity-work for a closer look.
set -euo pipefail
kiln=$(realpath "$1")
assets=${2:-../shared/assets}
root=$(cd "$(dirname "$0")/../.." && pwd)
work=/tmp/kiln-identity-work
rm -rf "$work"
mkdir -p "$work"
cd "$root"
q=(--quiet)
lm() { "$kiln" bake lightmap "$@" "${q[@]}"; }

# Light maps: authored UVs, generated UVs (OBJ), repacked glTF, adaptive, density, pictures, sky map.
lm fixtures/demo/demo.gltf --out "$work/demo" --resolution 256 --samples 64
lm fixtures/demo/demo.gltf --out "$work/demo-adaptive" --resolution 128 --target-error 0.06 --min-samples 16 --samples 256 --seed 3
lm fixtures/demo/demo.gltf --out "$work/demo-repack" --resolution 128 --samples 16 --repack --atlas-picture --bounces 1 --sky 0.2,0.3,0.4
lm fixtures/cornell-box/CornellBox-Original.obj --out "$work/cornell" --resolution 128 --samples 32 --bounces 4
lm fixtures/cornell-box/CornellBox-Original.obj --out "$work/cornell-density" --texel-density 20 --max-resolution 256 --samples 8 --padding 3
lm fixtures/demo/demo.gltf --out "$work/demo-skymap" --resolution 64 --samples 16 --sky-map "$work/demo/lightmap-0.exr" --threads 1
"$kiln" unwrap fixtures/cornell-box/CornellBox-Original.obj --out "$work/unwrap/cornell.gltf" "${q[@]}"
"$kiln" unwrap fixtures/demo/demo.gltf --out "$work/unwrap/demo.gltf" --repack --resolution 256 "${q[@]}"

# Normal maps from height: every kernel, wrap, channel, format, bits, mips, y-down; PNG and EXR height.
mkdir -p "$work/normal"
h="$assets/normal-tangent-mirror-test/NormalTangentMirrorTest_BaseColor.png"
if [ -f "$h" ]; then
  nb() { "$kiln" bake normal "$@" "${q[@]}"; }
  nb --height "$h" --out "$work/normal/h-accurate.png" --size 2 --height-scale 0.05
  nb --height "$h" --out "$work/normal/h-sobel.png" --kernel sobel --wrap clamp --channel g --bits 16 --y-down
  nb --height "$h" --out "$work/normal/h-scharr.png" --kernel scharr --format xy --mips
  nb --height "$h" --out "$work/normal/h-central.png" --kernel central --channel b
  nb --height "$work/demo/lightmap-0.exr" --out "$work/normal/h-exr.png" --height-scale 0.1
  helmet="$assets/damaged-helmet/DamagedHelmet.gltf"
  mirror="$assets/normal-tangent-mirror-test/NormalTangentMirrorTest.gltf"
  nb --high "$helmet" --low "$helmet" --out "$work/normal/helmet.png" --resolution 256 --samples 2 \
     --ao-out "$work/normal/helmet-ao.png" --ao-samples 8 --height-out "$work/normal/helmet-h.exr" \
     --miss-mask "$work/normal/helmet-miss.png" --write-mesh
  nb --high "$mirror" --low "$mirror" --out "$work/normal/mirror-object.png" --resolution 128 --space object --bits 16 --max-distance 0.1
  nb --high "$mirror" --low "$mirror" --out "$work/normal/mirror-ydown.png" --resolution 128 --y-down --padding 4 --seed 7
fi

cd "$work"
find . -type f | LC_ALL=C sort | while read -r f; do
  case "$f" in
    */bake.json) printf '%s  %s\n' "$(jq -S 'del(.timings_s, .stats.mrays_per_s)' "$f" | sha256sum | cut -d' ' -f1)" "$f (timings and Mrays/s removed)";;
    *) sha256sum "$f";;
  esac
done
