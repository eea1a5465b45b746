#!/usr/bin/env bash
# The multi-lane reproduction report (tools/reproduce-lanes): two-lane
# rings recorded, analysed from their recordings, every check must pass.
# About half a minute on two cores.
set -euo pipefail
cd "$(dirname "$0")/.."
source tools/tca-bin.sh
out=target/lanes-report
rm -rf "$out"
python3 -B tools/reproduce-lanes --out "$out" --tca "$tca"
rm -rf "$out"
echo "ci-lanes: all checks pass"
