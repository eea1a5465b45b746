#!/usr/bin/env bash
# Interop tests of tca recordings against readers nobody here wrote:
# Python mcap + mcap-protobuf-support, foxglove-schemas-protobuf, rerun
# (`rerun mcap convert` and its chunk reader), ajv with npm
# @foxglove/schemas, Python jsonschema for the tca.run metadata, and a
# Python websockets client of the live view. Installs them first (tools/interop-setup.sh).
# Usage: bash tools/ci-interop.sh
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
env_dir="$root/target/interop-env"
bash tools/interop-setup.sh "$env_dir"
py="$env_dir/venv/bin/python"
rerun="$env_dir/venv/bin/rerun"
# Keep rerun's settings (analytics off) inside the test environment.
export XDG_CONFIG_HOME="$env_dir/config"
"$rerun" analytics disable >/dev/null 2>&1 || true
export NODE_PATH="$env_dir/node/node_modules"

source tools/tca-bin.sh
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
checks="$root/tests/interop"
say() { printf -- '-- %s\n' "$*"; }

# `tca run ARGS...` dumped and recorded in both encodings as NAME, each
# recording checked against the dump and by `tca check` (WHAT names the
# run when it fails).
record_both() {
    local name=$1 what=$2
    shift 2
    "$tca" run "$@" --dump-states "$work/$name.jsonl" >/dev/null
    for enc in protobuf json; do
        "$tca" run "$@" --encoding "$enc" --out "$work/$name-$enc.mcap" >/dev/null
        "$py" "$checks/check_mcap.py" "$work/$name-$enc.mcap" "$work/$name.jsonl"
        "$tca" check "$work/$name-$enc.mcap" >/dev/null \
            || { echo "FAIL: tca check on $what ($enc)" >&2; exit 1; }
    done
}

# The JSON messages of recording NAME-json.mcap against the JSON Schemas.
json_valid() {
    "$py" "$checks/extract_json.py" "$work/$1-json.mcap" "$work/json-$1"
    node "$checks/validate_json.js" "$work/json-$1" "$root/schemas/json"
}

# Recording NAME-protobuf.mcap converted by rerun and its point clouds checked.
rerun_valid() {
    "$rerun" mcap convert "$work/$1-protobuf.mcap" -o "$work/$1.rrd" 2>/dev/null
    "$py" "$checks/check_rerun.py" "$work/$1.rrd"
}

args=(--cells 2000 --density 0.25 --warmup 20 --steps 300 --seed 7
      --p-ramp 0.0:0.4:50:250 --ring-every 7 --spacetime-every 13 --spacetime-width 500)

say "reference dump straight from the simulator"
"$tca" run "${args[@]}" --dump-states "$work/dump.jsonl" >/dev/null

say "protobuf recording (zstd) read by Python mcap, decoded through its descriptors"
"$tca" run "${args[@]}" --quiet --out "$work/rec.mcap" >/dev/null
"$py" "$checks/check_mcap.py" "$work/rec.mcap" "$work/dump.jsonl"

say "refuses to overwrite without --force"
if "$tca" run "${args[@]}" --quiet --out "$work/rec.mcap" >/dev/null 2>&1; then
    echo "FAIL: an existing recording was overwritten" >&2; exit 1
fi
"$py" "$checks/check_mcap.py" "$work/rec.mcap" "$work/dump.jsonl" >/dev/null

say "rerun mcap convert: image, points and metrics fields"
"$rerun" mcap convert "$work/rec.mcap" -o "$work/rec.rrd" 2>/dev/null
"$py" "$checks/check_rerun.py" "$work/rec.rrd"

say "JSON recording (lz4, time offset) read by Python mcap"
"$tca" run "${args[@]}" --quiet --encoding json --compression lz4 \
    --time-offset-ns 1700000000000000000 --out "$work/rec-json.mcap" >/dev/null
"$py" "$checks/check_mcap.py" "$work/rec-json.mcap" "$work/dump.jsonl"

say "JSON messages against @foxglove/schemas and schemas/json (ajv)"
"$py" "$checks/extract_json.py" "$work/rec-json.mcap" "$work/json"
node "$checks/validate_json.js" "$work/json" "$root/schemas/json"

say "uncompressed recording"
"$tca" run "${args[@]}" --quiet --compression none --out "$work/rec-none.mcap" >/dev/null
"$py" "$checks/check_mcap.py" "$work/rec-none.mcap" "$work/dump.jsonl"

say "every other model, recorded and compared with its own dump"
for model in stca stca-cc vdr-cc fi t2 t2-modified toca bjh tasep emmerich-rank; do
    margs=(--model "$model" --cells 500 --density 0.2 --warmup 5 --steps 100 --seed 3 --quiet)
    "$tca" run "${margs[@]}" --dump-states "$work/$model.jsonl" >/dev/null
    "$tca" run "${margs[@]}" --out "$work/$model.mcap" >/dev/null
    "$py" "$checks/check_mcap.py" "$work/$model.mcap" "$work/$model.jsonl" >/dev/null \
        || { echo "FAIL: --model $model" >&2; exit 1; }
done
echo "ok: 10 models"

say "the brake-light model: its lights (state field 9) in both encodings, on a ring and an open road"
bargs=(--model brake-light --cells 600 --vehicles 60 --warmup 5 --steps 200 --seed 3 --quiet)
for road in "" "--open 0.6:0.7"; do
    # shellcheck disable=SC2086 # $road is empty or two words
    "$tca" run "${bargs[@]}" $road --dump-states "$work/bl.jsonl" --force >/dev/null
    for enc in protobuf json; do
        # shellcheck disable=SC2086
        "$tca" run "${bargs[@]}" $road --encoding "$enc" --out "$work/bl-$enc.mcap" --force >/dev/null
        "$py" "$checks/check_mcap.py" "$work/bl-$enc.mcap" "$work/bl.jsonl" >/dev/null \
            || { echo "FAIL: --model brake-light $road ($enc)" >&2; exit 1; }
    done
done
json_valid bl
echo "ok: brake-light"

say "a ring of three road lanes: road lanes (state field 10) and identities in both encodings, concentric point clouds"
rargs=(--lanes 3 --lane-change symmetric --p-change 0.8 --cells 400 --density 0.25 --warmup 5
       --steps 200 --seed 3 --ring-every 5 --spacetime-width 200 --quiet)
record_both lanes "the three-lane recording" "${rargs[@]}"
json_valid lanes
rerun_valid lanes
echo "ok: three road lanes"

say "an open road of three road lanes (schema version 7): identities, next identities, leavers, lane changes in both encodings, parallel point clouds"
olargs=(--lanes 3 --open 0.7:0.8 --cells 300 --vehicles 60 --length 2 --light 150:9:5 --warmup 5
        --steps 200 --seed 3 --ring-every 5 --spacetime-width 200 --quiet)
record_both open-lanes "the three-lane open road" "${olargs[@]}"
json_valid open-lanes
rerun_valid open-lanes
echo "ok: an open road of three road lanes"

say "the brake-light model on two road lanes (look-back 4, so that lanes change): bodies of 5 cells, lights and road lanes in both encodings"
bargs=(--model brake-light --lanes 2 --ell-o-back 4 --cells 400 --vehicles 40 --warmup 5 --steps 150 --seed 3
       --ring-every 5 --quiet)
record_both bl-lanes "the two-lane brake-light recording" "${bargs[@]}"
echo "ok: long vehicles on two road lanes"

say "an open road with a traffic light: identities, leavers, both encodings"
oargs=(--cells 600 --vehicles 40 --open 0.5:0.6 --light 300:20:10 --warmup 10 --steps 400 --seed 5 --quiet)
"$tca" run "${oargs[@]}" --dump-states "$work/open.jsonl" >/dev/null
"$tca" run "${oargs[@]}" --out "$work/open.mcap" >/dev/null
"$py" "$checks/check_mcap.py" "$work/open.mcap" "$work/open.jsonl"
"$tca" run "${oargs[@]}" --encoding json --out "$work/open-json.mcap" >/dev/null
"$py" "$checks/check_mcap.py" "$work/open-json.mcap" "$work/open.jsonl"
json_valid open
for model in toca emmerich-rank tasep; do
    "$tca" run "${oargs[@]}" --model "$model" --dump-states "$work/open-$model.jsonl" >/dev/null
    "$tca" run "${oargs[@]}" --model "$model" --out "$work/open-$model.mcap" >/dev/null
    "$py" "$checks/check_mcap.py" "$work/open-$model.mcap" "$work/open-$model.jsonl" >/dev/null \
        || { echo "FAIL: open road, --model $model" >&2; exit 1; }
done
echo "ok: open roads under all three update schemes"

say "tca.run metadata against schemas/json/tca.run.json (jsonschema): new, restarted and version 1 recordings"
"$tca" run --cells 2000 --vehicles 300 --init-from "$work/rec.mcap@100" --warmup 0 --steps 20 \
    --quiet --ring-every 0 --spacetime-every 0 --out "$work/restart.mcap" >/dev/null
"$py" "$checks/check_run_metadata.py" "$root/schemas/json/tca.run.json" \
    "$work/rec.mcap" "$work/rec-json.mcap" "$work/open.mcap" "$work/open-tasep.mcap" \
    "$work/open-emmerich-rank.mcap" "$work/restart.mcap" "$work/bl-protobuf.mcap" "$work/lanes-protobuf.mcap" "$work/open-lanes-protobuf.mcap" \
    "$root/tests/fixtures/schema-v1/ring-protobuf.mcap" "$root/tests/fixtures/schema-v1/ring-json.mcap"

say "live view: a WebSocket client of tca run --live --out (channels, subscription, states, SIGINT)"
largs=(--cells 200 --density 0.2 --warmup 0 --seed 11 --quiet)
"$tca" run "${largs[@]}" --steps 4000 --dump-states "$work/live.jsonl" >/dev/null
timeout 60 "$py" "$checks/check_live.py" "$tca" "$work/live.jsonl" "$work/live.mcap" -- \
    "${largs[@]}" --steps 100000000 --rate 200
"$py" "$checks/check_mcap.py" "$work/live.mcap" "$work/live.jsonl" --interrupted

say "live view of two road lanes: each state's road lanes arrive and match --dump-states"
largs=(--lanes 2 --cells 200 --density 0.2 --warmup 0 --seed 11 --quiet)
"$tca" run "${largs[@]}" --steps 4000 --dump-states "$work/live-lanes.jsonl" >/dev/null
timeout 60 "$py" "$checks/check_live.py" "$tca" "$work/live-lanes.jsonl" "$work/live-lanes.mcap" -- \
    "${largs[@]}" --steps 100000000 --rate 200
"$py" "$checks/check_mcap.py" "$work/live-lanes.mcap" "$work/live-lanes.jsonl" --interrupted

say "live view of an open road of two road lanes: identities and road lanes arrive and match --dump-states"
largs=(--lanes 2 --open 0.6:0.7 --cells 200 --vehicles 40 --warmup 0 --seed 11 --quiet)
"$tca" run "${largs[@]}" --steps 4000 --dump-states "$work/live-open-lanes.jsonl" >/dev/null
timeout 60 "$py" "$checks/check_live.py" "$tca" "$work/live-open-lanes.jsonl" "$work/live-open-lanes.mcap" -- \
    "${largs[@]}" --steps 100000000 --rate 200
"$py" "$checks/check_mcap.py" "$work/live-open-lanes.mcap" "$work/live-open-lanes.jsonl" --interrupted

long=(--cells 20000 --density 0.2 --warmup 0 --steps 100000000 --quiet)

# SIGINT and SIGTERM alike: a finished file, marked interrupted, and a
# non-zero exit.
for sig in INT TERM; do
    say "SIG$sig: finished file, marked interrupted, non-zero exit"
    "$tca" run "${long[@]}" --out "$work/$sig.mcap" >/dev/null 2>"$work/$sig.err" &
    pid=$!
    sleep 1
    kill -"$sig" "$pid"
    status=0
    wait "$pid" || status=$?
    if [ "$status" -eq 0 ]; then echo "FAIL: run stopped by SIG$sig exited 0" >&2; exit 1; fi
    "$py" "$checks/check_mcap.py" "$work/$sig.mcap" --interrupted
done

say "SIGKILL: complete chunks stay readable"
"$tca" run "${long[@]}" --chunk-size 256K --out "$work/kill.mcap" >/dev/null 2>&1 &
pid=$!
sleep 1
kill -KILL "$pid"
wait "$pid" 2>/dev/null || true
# A killed run leaves its partial file, never a file under the final name.
if [ -e "$work/kill.mcap" ]; then echo "FAIL: a killed run left kill.mcap" >&2; exit 1; fi
mv "$work/.kill.mcap.partial-$pid" "$work/kill.mcap"
"$py" "$checks/check_truncated.py" "$work/kill.mcap" 10
"$rerun" mcap info --recover "$work/kill.mcap" >/dev/null 2>&1 \
    || { echo "FAIL: rerun mcap info --recover cannot read the killed file" >&2; exit 1; }

say "interop: all checks passed"
