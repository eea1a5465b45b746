#!/usr/bin/env bash
# What a user sees when replaying a recording: opens a fresh default
# recording in rerun's real viewer (headless, Mesa's software renderer)
# exactly as the README says, and checks the views, their errors and a
# screenshot (tests/interop/check_rerun_viewer.py); checks the Foxglove
# layout against the config keys its panels read
# (tests/interop/check_foxglove_layout.py). Screenshots are kept in
# target/rerun-viewer/. Takes about two minutes on a fresh machine, most
# of it installing.
# Usage: bash tools/ci-rerun.sh
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
say() { printf -- '-- %s\n' "$*"; }

say "Foxglove layout against the panels' config keys"
python3 tests/interop/check_foxglove_layout.py tools/foxglove-layout.json

if ! dpkg -s mesa-vulkan-drivers >/dev/null 2>&1; then
    say "installing mesa-vulkan-drivers (software Vulkan for the headless viewer)"
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers >/dev/null
fi
env_dir="$root/target/rerun-env"
# A venv without pip is one whose creation was cut short (a full disk):
# make it again rather than fail on it.
if [ ! -x "$env_dir/venv/bin/pip" ]; then
    rm -rf "$env_dir/venv"
    python3 -m venv "$env_dir/venv"
fi
"$env_dir/venv/bin/pip" install --quiet --disable-pip-version-check \
    -r tests/interop/requirements-viewer.txt
export PATH="$env_dir/venv/bin:$PATH"
# Keep rerun's settings (analytics off) and runtime files inside target/.
export XDG_CONFIG_HOME="$env_dir/config" XDG_RUNTIME_DIR="$env_dir/runtime"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
rerun analytics disable >/dev/null 2>&1 || true

source tools/tca-bin.sh
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
shots="$root/target/rerun-viewer"
rm -rf "$shots"

say "the blueprint script runs with this rerun-sdk"
python tools/rerun-blueprint.py "$work/generated.rbl" >/dev/null
python tools/rerun-blueprint.py --road "$work/generated-road.rbl" >/dev/null
say "the blueprints name the 3D view after what it shows: a ring, or an open road"
view_names() { { grep -a -o '[a-z]* (colour: speed, red: stopped)' "$1" || true; } | sort -u | tr '\n' ';'; }
for pair in "$work/generated.rbl:ring" tools/tca.rbl:ring "$work/generated-road.rbl:road" tools/tca-road.rbl:road; do
    file="${pair%:*}" kind="${pair##*:}"
    names="$(view_names "$file")"
    if [ "$names" != "$kind (colour: speed, red: stopped);" ]; then
        echo "FAIL: $file names its 3D view '$names', not '$kind (colour: speed, red: stopped)'" >&2
        exit 1
    fi
done

# As the README says: record, convert with a duration axis, open blueprint first.
convert() {
    rerun mcap convert "$1.mcap" --timeline-type duration --application-id tca -o "$1.rrd" 2>/dev/null
}
say "a default recording, converted and opened as the README says"
(cd "$work" && "$tca" run --quiet --out run.mcap >/dev/null && convert run)
(cd tests/interop && python check_rerun_viewer.py "$work/run.rrd" "$root/tools/tca.rbl" "$shots/ring" 5)

say "an open road with a light, the same way"
(cd "$work" && "$tca" run --cells 600 --open 0.5:0.6 --light 300:20:10 \
    --steps 2000 --quiet --out open.mcap >/dev/null && convert open)
(cd tests/interop && python check_rerun_viewer.py "$work/open.rrd" "$root/tools/tca-road.rbl" "$shots/open" 5 --open)
say "the brake-light model: vehicles 5 cells long, lit brake lights magenta"
(cd "$work" && "$tca" run --model brake-light --cells 600 --vehicles 70 \
    --steps 2000 --quiet --out bl.mcap >/dev/null && convert bl)
(cd tests/interop && python check_rerun_viewer.py "$work/bl.rrd" "$root/tools/tca.rbl" "$shots/brake-light" 5)
say "two road lanes: concentric circles, coloured by speed"
(cd "$work" && "$tca" run --lanes 2 --cells 600 --density 0.2 --steps 2000 --quiet \
    --out lanes.mcap >/dev/null && convert lanes)
(cd tests/interop && python check_rerun_viewer.py "$work/lanes.rrd" "$root/tools/tca.rbl" "$shots/lanes" 5 --lanes 2)
say "an open road of three road lanes with a light: parallel lines, coloured by speed"
(cd "$work" && "$tca" run --lanes 3 --cells 600 --open 0.5:0.6 --light 300:20:10 \
    --steps 2000 --quiet --out open-lanes.mcap >/dev/null && convert open-lanes)
(cd tests/interop && python check_rerun_viewer.py "$work/open-lanes.rrd" "$root/tools/tca-road.rbl" \
    "$shots/open-lanes" 5 --open --lanes 3)
say "the brake-light model on two road lanes: bodies of 5 cells on concentric circles, lights magenta"
(cd "$work" && "$tca" run --model brake-light --lanes 2 --cells 600 --vehicles 120 --steps 1000 \
    --quiet --out bl-lanes.mcap >/dev/null && convert bl-lanes)
(cd tests/interop && python check_rerun_viewer.py "$work/bl-lanes.rrd" "$root/tools/tca.rbl" \
    "$shots/brake-light-lanes" 5 --lanes 2 --lights)
say "rerun viewer: all checks passed"
