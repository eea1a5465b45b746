#!/usr/bin/env bash
# The seed paper's figures and numbers, reproduced quickly from recordings;
# fails if any check of the report fails.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet --bin tca
out=target/paper-quick
rm -rf "$out"
bash tools/reproduce-paper --quick --out "$out" --tca "$PWD/target/release/tca"
