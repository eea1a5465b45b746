#!/usr/bin/env bash
# Runs every check of the project. Usage: bash tools/test-all.sh
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s\n' "$*"; }

step "formatting"
cargo fmt --all -- --check

step "lints"
cargo clippy --workspace --all-targets -- -D warnings

step "Rust tests"
cargo test --workspace

for script in tools/ci-*.sh; do
  [ -e "$script" ] || continue
  step "$script"
  bash "$script"
done

step "all checks passed"
