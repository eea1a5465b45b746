"""Helpers shared by the interop checks: reading the simulator's reference
dump and rebuilding positions from a tca.State message."""

import json
import sys


def fail(msg):
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def read_dump(path):
    """One (positions, speeds, identities, leavers, brake lights, road
    lanes) tuple per step, as `tca run --dump-states` wrote them
    (identities and leavers are None on a ring, the brake lights [] for
    models without them, the road lanes [] with one road lane; with
    several, vehicles are in identity order), then, on an open road of
    several road lanes, each road lane's next identity and the leavers'
    road lanes and identities (None otherwise)."""
    steps = []
    with open(path) as f:
        for i, line in enumerate(f):
            d = json.loads(line)
            check(d["step"] == i, f"dump line {i} has step {d['step']}")
            steps.append((d["x"], d["v"], d.get("ids"), d.get("exited"), d.get("brake", []),
                          d.get("lane", []), d.get("next_ids"), d.get("exit_lanes"),
                          d.get("exit_ids")))
    return steps


def positions(cells, first, gaps, open_road=False):
    """x[0] = first, x[i + 1] = (x[i] + gap[i] + 1) mod cells (state.proto);
    on an open road nothing wraps and the last gap reaches the road's end."""
    out = []
    x = first
    for g in gaps:
        out.append(x)
        x = x + g + 1 if open_road else (x + g + 1) % cells
    if gaps and open_road:
        check(x == cells, "the gaps do not reach the end of the open road")
    elif gaps:
        check(x == first, "the gaps do not close the ring")
    return out
