#!/usr/bin/env bash
# The merge of a sharded Kiln bake (see shard.sbatch): submitted with
# `--dependency=afterok:<array job>`, it runs once every shard has written its
# part, checks that the parts are one bake's, and writes the bake to OUT
# (byte for byte what one `kiln bake lightmap` would have written).
#SBATCH --job-name=kiln-merge
#SBATCH --cpus-per-task=1
#SBATCH --output=kiln-merge-%j.log
set -euo pipefail
exec "${KILN:-kiln}" merge "$PARTS"/part-* --out "$OUT" --threads "${SLURM_CPUS_PER_TASK:-1}"
