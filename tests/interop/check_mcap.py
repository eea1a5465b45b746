"""Reads a tca recording with the Python `mcap` package and checks it
against the simulator's reference dump.

usage: check_mcap.py RECORDING [DUMP] [--interrupted]

* every message of the file is read, and the per-channel counts equal the
  summary's statistics;
* /tca/state, decoded through the descriptors embedded in the file
  (mcap-protobuf-support) or as plain JSON, gives exactly the positions and
  speeds of the dump, step by step from step 0, and on an open road its
  vehicles' identities and the speeds of those that left (of several road
  lanes: each road lane's next identity, the leavers' road lanes and
  identities too), and the road lanes' invariants hold by this script's
  own reading (rings and open roads of several road lanes);
* /tca/ring and /tca/spacetime parse with Foxglove's own protobuf classes
  (foxglove-schemas-protobuf), their timestamps equal the log times, and
  their contents agree with the states;
* the metadata tca.run and tca.summary are there and consistent.
"""

import base64
import json
import io
import math
import struct
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from PIL import Image

from common import check, fail, positions, read_dump

POINT_FIELDS = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("speed", 12, 7), ("id", 16, 5),
                ("red", 20, 1), ("green", 21, 1), ("blue", 22, 1), ("alpha", 23, 1)]
VIRIDIS = [(68, 1, 84), (71, 44, 122), (59, 82, 139), (44, 114, 142), (33, 145, 140),
           (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37)]


def speed_colour(v, vmax):
    """Red when stopped, else viridis at v / vmax (crates/tca-record)."""
    if v == 0:
        return (230, 25, 25)
    f = min(v / max(vmax, 1), 1.0) * 8
    i = min(int(f), 7)
    return tuple(round(a + (f - i) * (b - a)) for a, b in zip(VIRIDIS[i], VIRIDIS[i + 1]))

BRAKE = (255, 0, 220)

NS = 1_000_000_000


def drawn(x, v, ids, lights, length, cells, is_open, lanes=()):
    """The points of the vehicles: one per cell each covers (front first,
    on an open road none before the entry), with its speed, identity,
    colour (the rearmost one drawn magenta while its brake light is on:
    on an open road an entrant's rear cell before the entry is not drawn,
    so its light goes on cell 0) and road lane (0 with one road lane)."""
    out = []
    for i, (c, s) in enumerate(zip(x, v)):
        rear = min(length - 1, c) if is_open else length - 1
        for j in range(length):
            if is_open and c - j < 0:
                break
            lit = j == rear and i < len(lights) and lights[i] == 1
            lane = lanes[i] if lanes else 0
            out.append(((c - j) % cells, s, ids[i], BRAKE if lit else speed_colour(s, vmax_of[0]), lane))
    return out


# Road lane l is drawn on the circle of radius ring_radius - l * LANE_SPACING
# (crates/tca-record, views.rs): road lane 0, the rightmost, outermost.
LANE_SPACING = 8.0


def bodies(x, lanes, length, cells):
    """The cells every vehicle's body covers, as (road lane, cell): its
    front cell x and the length - 1 behind it."""
    return [(l, (c - j) % cells) for c, l in zip(x, lanes) for j in range(length)]


def lane_invariants(states, lanes_of, cells, road_lanes, length=1):
    """Independent of the recorder's code: on a ring of several road lanes
    (vehicles in identity order) every road lane holds each cell at most
    once (no two bodies of `length` cells overlap), and from step to step
    a vehicle changes at most one road lane, into cells that were empty
    there (beside no body), and moves by its speed."""
    changes = 0
    for t in sorted(states):
        x, v = states[t][0], states[t][1]
        lanes = lanes_of[t]
        check(len(lanes) == len(x), f"step {t}: {len(lanes)} road lanes for {len(x)} vehicles")
        check(all(0 <= l < road_lanes for l in lanes), f"step {t}: road lane out of range")
        taken = bodies(x, lanes, length, cells)
        check(len(set(taken)) == len(taken), f"step {t}: two vehicles in one cell of a road lane")
        if t - 1 in states:
            px, before = states[t - 1][0], lanes_of[t - 1]
            was = set(bodies(px, before, length, cells))
            for i in range(len(x)):
                check(abs(lanes[i] - before[i]) <= 1, f"step {t}: vehicle {i} changed more than one road lane")
                check((px[i] + v[i]) % cells == x[i], f"step {t}: vehicle {i} did not move by its speed")
                if lanes[i] != before[i]:
                    changes += 1
                    check(not set(bodies([px[i]], [lanes[i]], length, cells)) & was,
                          f"step {t}: vehicle {i} changed into a taken cell")
    return changes


def open_lane_invariants(states, lanes_of, roads, cells, road_lanes, length=1):
    """Independent of the recorder's code: on an open road of several road
    lanes (schema version 7) the vehicles are listed road lane by road
    lane, each in driving order, each identity once; no two bodies of a
    road lane overlap; from step to step every vehicle is on the road or
    among the leavers, a leaver left past the end from its cell by its exit
    speed, a vehicle on the road changed at most one road lane, into cells
    that were empty there (beside no body), and moved by its speed, and an
    entrant stands at cell 0 of its road lane with that road lane's next
    identity (road lane l's count from l * 2^48), one a road lane at most.
    Returns the lane changes, entries and exits seen."""
    changes = entries = exits = 0
    for t in sorted(states):
        x, v = states[t][0], states[t][1]
        lanes = lanes_of[t]
        ids, next_ids, exit_speeds, exit_lanes, exit_ids = roads[t]
        check(len(lanes) == len(x) == len(ids), f"step {t}: {len(lanes)} road lanes, {len(ids)} identities for {len(x)} vehicles")
        check(len(next_ids) == road_lanes, f"step {t}: {len(next_ids)} next identities")
        check(len(exit_speeds) == len(exit_lanes) == len(exit_ids), f"step {t}: leavers")
        order = list(zip(lanes, x))
        check(order == sorted(set(order)), f"step {t}: not listed road lane by road lane in driving order")
        check(len(set(ids)) == len(ids), f"step {t}: an identity given twice")
        check(all(0 <= l < road_lanes for l in lanes), f"step {t}: road lane out of range")
        for l in range(road_lanes):
            fronts = [c for c, ll in zip(x, lanes) if ll == l]
            check(all(b - a >= length for a, b in zip(fronts, fronts[1:])),
                  f"step {t}: two bodies overlap in road lane {l}")
        if t - 1 not in states:
            continue
        px, pv, before = states[t - 1][0], states[t - 1][1], lanes_of[t - 1]
        pids, pnext = roads[t - 1][0], roads[t - 1][1]
        was = {i: k for k, i in enumerate(pids)}
        now = {i: k for k, i in enumerate(ids)}
        gone = {i: k for k, i in enumerate(exit_ids)}
        taken = set()
        for c, l in zip(px, before):
            taken.update((l, c - j) for j in range(length) if c - j >= 0)
        for i, k in was.items():
            check((i in now) != (i in gone), f"step {t}: vehicle {i} neither on the road nor among the leavers (or both)")
            if i in gone:
                e = gone[i]
                check(px[k] + exit_speeds[e] >= cells, f"step {t}: vehicle {i} left short of the end")
                to = exit_lanes[e]
                exits += 1
            else:
                j = now[i]
                check(px[k] + v[j] == x[j], f"step {t}: vehicle {i} did not move by its speed")
                to = lanes[j]
            check(abs(to - before[k]) <= 1, f"step {t}: vehicle {i} changed more than one road lane")
            if to != before[k]:
                changes += 1
                body = {(to, px[k] - j) for j in range(length)}
                check(px[k] - length + 1 >= 0 and not body & taken,
                      f"step {t}: vehicle {i} changed into a taken cell")
        per_lane = [0] * road_lanes
        for i, j in now.items():
            if i in was:
                continue
            l = lanes[j]
            check(i == pnext[l] and (x[j], v[j]) == (0, 0) and i >> 48 == l,
                  f"step {t}: entrant {i} not at cell 0 of road lane {l} with its next identity {pnext[l]}")
            per_lane[l] += 1
            entries += 1
        check(all(n <= 1 for n in per_lane), f"step {t}: two entrants in one road lane")
        check([a + n for a, n in zip(pnext, per_lane)] == next_ids, f"step {t}: next identities")
        check(set(exit_ids) <= set(was), f"step {t}: a leaver that was not on the road")
    return changes, entries, exits


vmax_of = [1]


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    interrupted = "--interrupted" in sys.argv
    path = args[0]
    dump = read_dump(args[1]) if len(args) > 1 else None

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        check(summary is not None, "no summary section")
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        counts = {}
        topics = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            topics[channel.topic] = (channel.message_encoding, schema.name, schema.encoding)
            check(message.log_time == message.publish_time, "log_time != publish_time")
        stats = summary.statistics
        by_id = {c.id: c.topic for c in summary.channels.values()}
        expected = {by_id[i]: n for i, n in stats.channel_message_counts.items()}
        check(counts == expected, f"read {counts}, summary says {expected}")
        check(sum(counts.values()) == stats.message_count, "message count differs from summary")

        enc = topics["/tca/state"][0]
        check(enc in ("protobuf", "json"), f"unexpected encoding {enc}")
        names = {t: v[1] for t, v in topics.items()}
        check(names["/tca/state"] == "tca.State", names)
        check(names["/tca/metrics"] == "tca.Metrics", names)
        check(names.get("/tca/ring", "foxglove.PointCloud") == "foxglove.PointCloud", names)
        check(names.get("/tca/spacetime", "foxglove.CompressedImage") == "foxglove.CompressedImage", names)
        check(names.get("/tca/checkpoint", "tca.Checkpoint") == "tca.Checkpoint", names)

        run = meta.get("tca.run")
        check(run is not None, "no tca.run metadata")
        end = meta.get("tca.summary")
        check(end is not None, "no tca.summary metadata")
        config = json.loads(run["config"])
        for key in ("model", "cells", "vehicles", "vmax", "p0", "p", "init", "init_speed", "seed"):
            check(key in config, f"tca.run config lacks {key}")
        check(run["schema_version"] == "7", f"schema version {run['schema_version']}")
        check(run["scheme"] in ("parallel", "sequential", "random-sequential"), "scheme")
        check(run["rng_algorithm"], "no RNG algorithm")
        check(json.loads(run["command_line"])[0].endswith("tca"), "command line")
        check(end["interrupted"] == ("true" if interrupted else "false"), f"interrupted = {end['interrupted']}")
        cells = config["cells"]
        vmax = config["vmax"]
        vmax_of[0] = vmax
        length = (config.get("extra") or {}).get("length", 1)
        road_lanes = (config.get("extra") or {}).get("road_lanes", 1)
        # Version 7: an open road of several road lanes lists its road
        # lanes one after another; its positions decode as a ring's.
        open_lanes = road_lanes > 1 and (config.get("extra") or {}).get("open") is not None
        roads = {}

        # States, decoded by an independent decoder.
        states = {}
        # Schema version 5: the brake lights (brake-light model; [] else);
        # version 6: the road lanes (several road lanes; [] else).
        brakes = {}
        lanes_of = {}
        if enc == "protobuf":
            for _, channel, message, st in reader.iter_decoded_messages(topics=["/tca/state"]):
                x = positions(st.cells, st.first_position, list(st.gap), st.open and not open_lanes)
                road = (st.next_id, list(st.exit_speed)) if st.open else None
                roads[st.step] = (list(st.id), list(st.lane_next_id), list(st.exit_speed),
                                  list(st.exit_lane), list(st.exit_id))
                states[st.step] = (x, list(st.speed), message.log_time, road)
                brakes[st.step] = list(st.brake)
                lanes_of[st.step] = list(st.lane)
        else:
            for _, channel, message in reader.iter_messages(topics=["/tca/state"]):
                st = json.loads(message.data)
                is_open = st.get("open", False)
                x = positions(st["cells"], st["first_position"], st["gap"], is_open and not open_lanes)
                road = None
                if is_open:
                    road = (st.get("next_id", 0), list(base64.b64decode(st.get("exit_speed", ""))))
                roads[st["step"]] = (st.get("id", []), st.get("lane_next_id", []),
                                     list(base64.b64decode(st.get("exit_speed", ""))),
                                     list(base64.b64decode(st.get("exit_lane", ""))), st.get("exit_id", []))
                states[st["step"]] = (x, list(base64.b64decode(st["speed"])), message.log_time, road)
                brakes[st["step"]] = list(base64.b64decode(st.get("brake", "")))
                lanes_of[st["step"]] = list(base64.b64decode(st.get("lane", "")))
        last = int(end["last_step"])
        check(sorted(states) == list(range(last + 1)), "state steps are not exactly 0..=last_step")
        offset = int(run["time_offset_ns"])
        for t, (_, _, time, _) in states.items():
            check(time == offset + t * NS, f"log time of step {t} is {time}")
        is_open = config.get("extra", {}).get("open") is not None
        check(all((s[3] is not None) == is_open for s in states.values()), "open flag differs from tca.run")
        if dump is not None:
            if not interrupted:
                check(len(dump) == len(states), f"{len(states)} states but {len(dump)} dump lines")
            for t, (x, v, _, road) in states.items():
                check(x == dump[t][0], f"positions differ at step {t}")
                check(v == dump[t][1], f"speeds differ at step {t}")
                check(brakes[t] == dump[t][4], f"brake lights differ at step {t}")
                check(lanes_of[t] == dump[t][5], f"road lanes differ at step {t}")
                if open_lanes:
                    ids, next_ids, exited, exit_lanes, exit_ids = roads[t]
                    check(ids == dump[t][2], f"identities differ at step {t}")
                    check(exited == dump[t][3], f"leavers differ at step {t}")
                    check(next_ids == dump[t][6], f"next identities differ at step {t}")
                    check(exit_lanes == dump[t][7] and exit_ids == dump[t][8], f"leavers differ at step {t}")
                elif road is not None:
                    next_id, exited = road
                    ids = [next_id - 1 - i for i in range(len(x))]
                    check(ids == dump[t][2], f"identities differ at step {t}")
                    check(exited == dump[t][3], f"leavers differ at step {t}")

        lane_changes = 0
        open_said = ""
        if open_lanes:
            lane_changes, entries, exits = open_lane_invariants(states, lanes_of, roads, cells, road_lanes, length)
            open_said = f", {entries} entries, {exits} exits"
        elif road_lanes > 1:
            lane_changes = lane_invariants(states, lanes_of, cells, road_lanes, length)
        else:
            check(all(not l for l in lanes_of.values()), "road lanes in a recording of one road lane")

        # Metrics agree with the states.
        warmup = int(run["warmup"])
        n_metrics = 0
        for _, _, message, m in (
            reader.iter_decoded_messages(topics=["/tca/metrics"]) if enc == "protobuf"
            else ((None, None, msg, None) for _, _, msg in reader.iter_messages(topics=["/tca/metrics"]))
        ):
            if m is None:
                d = json.loads(message.data)
            else:
                d = {k: getattr(m, k) for k in ("step", "density", "flow", "stopped", "vehicles", "warmup")}
            x, v, _, _ = states[d["step"]]
            check(d["vehicles"] == len(v), "vehicle count")
            # Under the random-sequential update (tasep) flow and stopped
            # count the movement during the step, not the stored speeds.
            if config["model"] != "tasep" or d["step"] == 0:
                check(d["stopped"] == sum(1 for s in v if s == 0), f"stopped at step {d['step']}")
                # Several road lanes: density and flow per road lane on average.
                check(math.isclose(d["flow"], sum(v) / (cells * road_lanes), rel_tol=1e-12, abs_tol=1e-15), "flow")
            check(d["warmup"] == (d["step"] <= warmup), "warm-up flag")
            n_metrics += 1
        check(n_metrics == len(states), "one metrics message per state")

        # Foxglove types, parsed with Foxglove's own classes.
        ring_every = int(run["ring_every"])
        rings = 0
        for _, _, message in reader.iter_messages(topics=["/tca/ring"]):
            if enc == "protobuf":
                pc = PointCloud.FromString(message.data)
                data, sec, nsec, stride = pc.data, pc.timestamp.seconds, pc.timestamp.nanos, pc.point_stride
                fields = [(f.name, f.offset, f.type) for f in pc.fields]
            else:
                d = json.loads(message.data)
                data = base64.b64decode(d["data"])
                sec, nsec, stride = d["timestamp"]["sec"], d["timestamp"]["nsec"], d["point_stride"]
                fields = [(f["name"], f["offset"], f["type"]) for f in d["fields"]]
            check(sec * NS + nsec == message.log_time, "point cloud timestamp differs from log time")
            step = (message.log_time - offset) // NS
            check(step % ring_every == 0, f"ring message at step {step}")
            # Types of foxglove.PackedElementField: 7 float32, 5 uint32, 1 uint8.
            check(fields == POINT_FIELDS and stride == 24, f"fields {fields}, stride {stride}")
            check(run["ring_fields"] == ",".join(f[0] for f in fields), "ring_fields metadata")
            radius = float(run["ring_radius"])
            x, v, road = states[step][0], states[step][1], states[step][3]
            if open_lanes:
                # The entry road lane in the top four bits, the number
                # within its entrants below.
                ids = [(i >> 48) << 28 | (i & 0x0FFFFFFF) for i in roads[step][0]]
            elif is_open:
                # An open road is drawn as a line of length 2 R centred on
                # the origin; identities count down from next_id - 1.
                ids = [(road[0] - 1 - i) % 2**32 for i in range(len(v))]
            else:
                ids = list(range(len(v)))
            want = drawn(x, v, ids, brakes[step], length, cells, is_open, lanes_of[step])
            check(len(data) == stride * len(want), "point count")
            pts = [struct.unpack_from("<ffffI4B", data, i * stride) for i in range(len(want))]
            check([p[3] for p in pts] == [float(w[1]) for w in want], f"point speeds differ at step {step}")
            check([p[5:8] for p in pts] == [w[3] for w in want], f"point colours at step {step}")
            check(all(p[8] == 255 for p in pts), "alpha")
            if is_open:
                # Several road lanes: road lane l on the line y = 8 l.
                xy = [(radius * (2 * w[0] / cells - 1), LANE_SPACING * w[4]) for w in want]
            else:
                r = [radius - LANE_SPACING * w[4] for w in want]
                xy = [(rr * math.cos(2 * math.pi * w[0] / cells), rr * math.sin(2 * math.pi * w[0] / cells))
                      for w, rr in zip(want, r)]
            check([p[4] for p in pts] == [w[2] for w in want], f"point identities differ at step {step}")
            check(all(abs(p[0] - a) < 1e-3 and abs(p[1] - b) < 1e-3 and p[2] == 0 for p, (a, b) in zip(pts, xy)),
                  f"points off the drawn road at step {step}")
            rings += 1
        check(rings == counts.get("/tca/ring", 0) and (ring_every == 0 or rings > 0), "ring messages")

        images = 0
        for _, _, message in reader.iter_messages(topics=["/tca/spacetime"]):
            if enc == "protobuf":
                img = CompressedImage.FromString(message.data)
                fmt, png = img.format, img.data
                sec, nsec = img.timestamp.seconds, img.timestamp.nanos
            else:
                d = json.loads(message.data)
                fmt, png = d["format"], base64.b64decode(d["data"])
                sec, nsec = d["timestamp"]["sec"], d["timestamp"]["nsec"]
            check(sec * NS + nsec == message.log_time, "image timestamp differs from log time")
            check(fmt == "png", f"image format {fmt}")
            # Pillow decodes the PNG (1-bit grey unbinned, else 8-bit grey).
            pic = Image.open(io.BytesIO(png))
            check(pic.format == "PNG", f"image is {pic.format}")
            w, h = pic.size
            data = pic.convert("L").tobytes()
            check(w == int(run["spacetime_width"]) and h > 0, "image layout")
            step = (message.log_time - offset) // NS
            # Every row is the occupancy of its step's cells, the newest last.
            binw = int(run["spacetime_bin"])
            for r in range(h):
                t = step - (h - 1 - r)
                occupied = [0] * w
                for xi in states[t][0]:
                    occupied[xi // binw] += 1
                row = data[r * w:(r + 1) * w]
                for j in range(w):
                    # Several road lanes count together: R cells a column.
                    size = (binw if j + 1 < w else cells - (w - 1) * binw) * road_lanes
                    check(row[j] == 255 - occupied[j] * 255 // size, f"pixel {j} of step {t} in the image of step {step}")
            images += 1
        check(images == counts.get("/tca/spacetime", 0), "image messages")

    lanes_said = f", {road_lanes} road lanes with {lane_changes} lane changes{open_said}" if road_lanes > 1 else ""
    print(f"ok: {path}: {sum(counts.values())} messages ({enc}), {len(states)} states match "
          f"{'the dump' if dump else 'their own invariants'}, {rings} point clouds, {images} images"
          f"{lanes_said}")


if __name__ == "__main__":
    main()
