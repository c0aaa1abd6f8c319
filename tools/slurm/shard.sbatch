#!/usr/bin/env bash
# One shard of a Kiln light-map bake, as one task of a Slurm job array
# (docs/SHARDS.md). Submit the array, then the merge after it:
#
#   export SCENE=/shared/level/level.gltf PARTS=/shared/level/parts OUT=/shared/level/bake
#   J=$(sbatch --parsable --array=0-15 tools/slurm/shard.sbatch)
#   sbatch --dependency=afterok:$J tools/slurm/merge.sbatch
#
# SCENE, PARTS and OUT lie on a file system every node sees. KILN_ARGS holds the
# bake's flags (the same for every shard, or the merge refuses the parts); KILN
# the kiln binary if it is not on PATH. `--shard auto` reads the task's index and
# the array's size from SLURM_ARRAY_TASK_ID / _MIN / _STEP / _COUNT.
#SBATCH --job-name=kiln-shard
#SBATCH --cpus-per-task=1
#SBATCH --output=kiln-shard-%A_%a.log
set -euo pipefail
# shellcheck disable=SC2086 # KILN_ARGS is a list of flags.
exec "${KILN:-kiln}" bake lightmap "$SCENE" --out "$PARTS/part-$SLURM_ARRAY_TASK_ID" \
  --shard auto --threads "${SLURM_CPUS_PER_TASK:-1}" ${KILN_ARGS:-}
