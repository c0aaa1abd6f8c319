#!/usr/bin/env bash
# A sharded bake on a real scheduler: installs Debian's slurm-wlm and munge if
# they are missing, starts a one-node Slurm cluster on localhost (munged,
# slurmctld, slurmd; NodeName=localhost CPUs=2) with every file of it in a
# temporary directory, submits tools/slurm/shard.sbatch as a job array and
# tools/slurm/merge.sbatch after it (--dependency=afterok), waits, and compares
# the merged bake with a single-process bake byte for byte (bake.json: without
# its measured seconds). Stops the daemons and removes the directory on any exit.
#
# Usage: tools/slurm/cluster-test.sh [SHARDS]   (default 3; KILN: the binary,
# default target/debug/kiln; needs root for apt-get and for jobs run as root).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
shards=${1:-3}
kiln=${KILN:-$root/target/debug/kiln}
say() { echo "slurm: $*"; }
[ -x "$kiln" ] || { say "no kiln binary at $kiln (cargo build -p kiln-cli)"; exit 2; }
if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
  say "installing slurm-wlm and munge"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi

work=$(mktemp -d /tmp/kiln-slurm-XXXXXX)
export SLURM_CONF=$work/slurm.conf
cleanup() {
  status=$?
  scancel --quiet --full --user="$(id -un)" 2>/dev/null || true
  for d in slurmd slurmctld munged; do
    [ -f "$work/$d.pid" ] && kill "$(cat "$work/$d.pid")" 2>/dev/null || true
  done
  sleep 1
  for d in slurmd slurmctld munged; do
    [ -f "$work/$d.pid" ] && kill -9 "$(cat "$work/$d.pid")" 2>/dev/null || true
  done
  if [ "$status" -ne 0 ]; then
    for log in "$work"/*.log; do
      [ -f "$log" ] && { say "--- $(basename "$log") (last lines)"; tail -n 15 "$log"; }
    done
  fi
  rm -rf "$work"
  exit "$status"
}
trap cleanup EXIT
mkdir -p "$work/spool" "$work/state" "$work/scene" "$work/parts"

# munge, with its own key, socket and files: nothing of the machine's is touched.
mungekey --create --keyfile="$work/munge.key"
chmod 0400 "$work/munge.key"
munged --force --key-file="$work/munge.key" --socket="$work/munge.sock" \
  --pid-file="$work/munged.pid" --log-file="$work/munged.log" --seed-file="$work/munged.seed" \
  || { say "munged did not start (see munged.log)"; exit 1; }

port=$((20000 + RANDOM % 20000))
user=$(id -un)
cat > "$SLURM_CONF" <<CONF
ClusterName=kiln-ci
SlurmctldHost=localhost
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
AuthInfo=socket=$work/munge.sock
SlurmctldPort=$port
SlurmdPort=$((port + 1))
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
NodeName=localhost CPUs=2 State=UNKNOWN
PartitionName=kiln Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld -c || { say "slurmctld did not start"; exit 1; }
slurmd -N localhost || { say "slurmd did not start"; exit 1; }
for _ in $(seq 60); do
  state=$(sinfo -h -n localhost -o %T 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 1
done
[ "$state" = idle ] || { say "node localhost is '${state:-unknown}' after 60 s, not idle"; exit 1; }
say "cluster up: $(sinfo -h -o '%P %D node(s) %c CPUs %T')"

# The scene and every part on the "shared" file system: $work.
cp "$root/fixtures/demo/demo.gltf" "$root/fixtures/demo/demo.bin" "$work/scene/"
export KILN=$kiln SCENE=$work/scene/demo.gltf PARTS=$work/parts OUT=$work/merged
export KILN_ARGS="--resolution 64 --samples 16 --quiet"
# shellcheck disable=SC2086
"$kiln" bake lightmap "$SCENE" --out "$work/single" $KILN_ARGS

array=$(sbatch --parsable --chdir="$work" --array=0-$((shards - 1)) "$root/tools/slurm/shard.sbatch")
merge=$(sbatch --parsable --chdir="$work" --dependency=afterok:"$array" "$root/tools/slurm/merge.sbatch")
say "submitted array job $array ($shards shards) and merge job $merge"
for _ in $(seq 300); do
  state=$(scontrol show job "$merge" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n 1)
  case "$state" in
    COMPLETED) break ;;
    FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY)
      say "merge job $merge ended $state"
      cat "$work"/kiln-*.log 2>/dev/null || true
      exit 1 ;;
  esac
  sleep 1
done
[ "$state" = COMPLETED ] || { say "merge job $merge is ${state:-unknown} after 300 s"; exit 1; }
for i in $(seq 0 $((shards - 1))); do
  [ -f "$work/parts/part-$i/part.json" ] || { say "shard $i wrote no part"; exit 1; }
done

# Byte for byte, bake.json without its measured seconds.
python3 - "$work/single" "$OUT" <<'PY'
import json, os, sys
a, b = sys.argv[1], sys.argv[2]
fa, fb = sorted(os.listdir(a)), sorted(os.listdir(b))
assert fa == fb, f"files differ: {fa} vs {fb}"
def load(d, f):
    data = open(os.path.join(d, f), "rb").read()
    if f != "bake.json":
        return data
    m = json.loads(data)
    del m["timings_s"]
    del m["stats"]["mrays_per_s"]
    return m
for f in fa:
    assert load(a, f) == load(b, f), f"{f} differs from the single-process bake"
print(f"slurm: merged bake equals the single-process bake: {len(fa)} files")
PY
say "OK: $shards shards on Slurm $(sinfo -V | cut -d' ' -f2), merged after them"
