#!/usr/bin/env bash
# Interleaved A/B of two `kiln` binaries' light-map bakes on one machine, in one run:
#   tools/bench/scripts/ab-bake.sh OLD/kiln NEW/kiln ROUNDS -- SCENE [bake flags]
# Bakes with OLD and NEW alternately ROUNDS times each (into a temporary
# directory, --quiet) and prints the medians of bake.json's timings_s.trace (the
# trace stage, in full precision; the summary line rounds to 10 ms) and new/old.
# Bakes that should be bit-identical can be checked with cmp on the two last
# outputs, which it leaves in the temporary directory it names.
set -euo pipefail
old=$1 new=$2 rounds=$3
shift 3
[ "${1:-}" = "--" ] && shift
tmp=$(mktemp -d)
trace() { python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["timings_s"]["trace"])' "$1/bake.json"; }
for ((i = 0; i < rounds; i++)); do
  for side in old new; do
    rm -rf "$tmp/$side-out"
    "${!side}" bake lightmap "$@" --out "$tmp/$side-out" --quiet
    trace "$tmp/$side-out" >>"$tmp/$side"
  done
done
python3 - "$tmp/old" "$tmp/new" <<'PY'
import sys, statistics as st
o, n = ([float(l) for l in open(f)] for f in sys.argv[1:3])
mo, mn = st.median(o), st.median(n)
print(f"trace stage: old {mo:.4f} s  new {mn:.4f} s  new/old {mn/mo:.3f}x  (medians of {len(o)})")
PY
echo "last outputs: $tmp/old-out $tmp/new-out"
