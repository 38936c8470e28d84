#!/bin/sh
# levsim robust as a Slurm job array: every task evaluates one shard (`--shard auto` reads
# SLURM_ARRAY_TASK_ID, _MIN, _STEP and _COUNT) and writes part-<task>.json in the job's
# working directory. Afterwards, once: levsim robust merge part-*.json -o result.json
#
#   sbatch scripts/slurm-robust.sbatch                    # 64 shards of 1 000 000 samples
#   sbatch --array=1-8 --export=ALL,SAMPLES=10000 scripts/slurm-robust.sbatch
#
# SAMPLES, SEED and LEVSIM (the levsim binary) may be set in the environment; the study
# must be the same for every task, so set them for the whole array.
#SBATCH --array=1-64
#SBATCH --job-name=levsim-robust
#SBATCH --cpus-per-task=1
set -eu
"${LEVSIM:-levsim}" robust --samples "${SAMPLES:-1000000}" --seed "${SEED:-7}" \
  --threads "${SLURM_CPUS_PER_TASK:-1}" --shard auto -o "part-${SLURM_ARRAY_TASK_ID}.json"
