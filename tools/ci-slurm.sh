#!/usr/bin/env bash
# End-to-end test of `tca sweep --engine slurm` on a real single-node Slurm
# cluster started here: submit a small sweep as a job array, wait for the
# dependent merge job, compare with the same sweep run locally, stop the
# daemons by their pids.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -q -p tca-cli
tca=$PWD/target/debug/tca
work=$(mktemp -d)
state="$work/slurm"
trap 'bash tools/slurm-local.sh stop "$state"; rm -rf "$work"' EXIT
bash tools/slurm-local.sh start "$state"
export SLURM_CONF="$state/slurm.conf"

study=(--cells 200 --densities 0.05:0.95:0.05 --p0 0,0.5 --p 0.1,1 --warmup 100 --steps 400)
"$tca" sweep "${study[@]}" --out "$work/local" --quiet
read -r array merge < <("$tca" sweep "${study[@]}" --out "$work/slurm-run" --engine slurm --shards 5 --array-limit 2)
echo "array job $array, merge job $merge"
for _ in $(seq 180); do
  if ! squeue -h -j "$array,$merge" 2>/dev/null | grep -q .; then break; fi
  sleep 1
done
state_of() { scontrol show job "$1" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | sort -u | tr '\n' ' '; }
echo "array: $(state_of "$array"); merge: $(state_of "$merge")"
cmp "$work/local/fundamental.csv" "$work/slurm-run/fundamental.csv"
echo "slurm sweep: merged fundamental.csv is byte-identical to the local run ($(($(wc -l < "$work/local/fundamental.csv") - 1)) points)"

# Resubmitting is idempotent: every shard is already complete, the merge reproduces the same file.
"$tca" sweep --spec "$work/slurm-run/slurm/study.toml" --out "$work/slurm-run" --shard 3/5 2>&1 | grep -q "already complete"
echo "slurm sweep: a rerun shard is skipped"
