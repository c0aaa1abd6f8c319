#!/usr/bin/env bash
# Interleaved A/B of two kiln-bench binaries on one machine, in one run:
#   tools/bench/scripts/ab.sh OLD/kiln-bench NEW/kiln-bench ROUNDS -- raw SCENE --repeat 3
# Runs OLD and NEW alternately ROUNDS times each and prints every "N Mrays/s
# (X/thread)" figure as old median, new median and new/old, so machine noise
# hits both sides alike (medians of interleaved runs, as docs/bench asks).
set -euo pipefail
old=$1 new=$2 rounds=$3
shift 3
[ "${1:-}" = "--" ] && shift
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for ((i = 0; i < rounds; i++)); do
  "$old" "$@" 2>/dev/null | grep -o '[0-9.]*/thread' | sed 's|/thread||' | paste -sd' ' >>"$tmp/old"
  "$new" "$@" 2>/dev/null | grep -o '[0-9.]*/thread' | sed 's|/thread||' | paste -sd' ' >>"$tmp/new"
done
python3 - "$tmp/old" "$tmp/new" <<'PY'
import sys, statistics as st
rows = [[list(map(float, l.split())) for l in open(f)] for f in sys.argv[1:3]]
for k in range(len(rows[0][0])):
    o = st.median(r[k] for r in rows[0]); n = st.median(r[k] for r in rows[1])
    print(f"figure {k}: old {o:.2f}  new {n:.2f}  Mrays/s/thread  new/old {n/o:.2f}x  (medians of {len(rows[0])})")
PY
