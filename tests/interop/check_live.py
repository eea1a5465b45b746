"""`tca run --live` as a Foxglove client sees it, over a real WebSocket
(the `websockets` package, not the SDK that serves it): the channels
advertised with their schemas, a subscription, message data frames whose
tca.State payloads decode through the advertised FileDescriptorSet to the
simulator's own states (with --lanes above 1, each vehicle's road lane
too, field 10, in identity order), a second client after the first has gone, then a
SIGINT that stops the run.

usage: check_live.py TCA DUMP OUT.mcap -- RUN_ARGS...
"""

import base64
import json
import signal
import socket
import struct
import subprocess
import sys
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

from common import check, fail, positions, read_dump

# The Foxglove SDK's server speaks the Foxglove WebSocket protocol under
# this subprotocol name (and its v1.1, schemas by reference).
SUBPROTOCOL = "foxglove.sdk.v1"
TOPICS = {"/tca/state", "/tca/metrics", "/tca/ring", "/tca/spacetime", "/tca/checkpoint"}
NS = 1_000_000_000
# Every wait is bounded; the whole check takes a few seconds.
TIMEOUT = 10.0


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connect_when_up(uri, proc):
    deadline = time.monotonic() + TIMEOUT
    while True:
        try:
            return connect(uri, subprotocols=[SUBPROTOCOL], open_timeout=2, max_size=None)
        except OSError:
            if proc.poll() is not None:
                fail(f"tca exited with {proc.returncode} before serving: {proc.stderr.read()}")
            if time.monotonic() > deadline:
                fail(f"nothing listens on {uri}")
            time.sleep(0.05)


def recv_op(ws, op):
    """The next JSON message with this op (status messages may come between)."""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        msg = ws.recv(timeout=TIMEOUT)
        if isinstance(msg, str):
            d = json.loads(msg)
            if d.get("op") == op:
                return d
    fail(f"no {op} message")


def message_class(channel):
    check(channel["schemaEncoding"] == "protobuf", channel)
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def handshake(ws):
    info = recv_op(ws, "serverInfo")
    check(info.get("name") == "tca run", f"server name {info.get('name')}")
    adv = recv_op(ws, "advertise")
    channels = {c["topic"]: c for c in adv["channels"]}
    check(set(channels) == TOPICS, f"advertised {sorted(channels)}")
    for topic, schema in [
        ("/tca/state", "tca.State"),
        ("/tca/metrics", "tca.Metrics"),
        ("/tca/ring", "foxglove.PointCloud"),
        ("/tca/spacetime", "foxglove.CompressedImage"),
        ("/tca/checkpoint", "tca.Checkpoint"),
    ]:
        c = channels[topic]
        check(c["encoding"] == "protobuf" and c["schemaName"] == schema, c)
    return channels


def frames(ws, want):
    """Message data frames until `want(subscription, log_time, payload)`
    says enough."""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        msg = ws.recv(timeout=TIMEOUT)
        if isinstance(msg, str):
            continue
        check(msg[0] == 0x01, f"binary opcode {msg[0]}")
        sub, log_time = struct.unpack_from("<IQ", msg, 1)
        if want(sub, log_time, msg[13:]):
            return
    fail("too few messages")


def main():
    sep = sys.argv.index("--")
    tca, dump_path, out = sys.argv[1:sep]
    run_args = sys.argv[sep + 1:]
    dump = read_dump(dump_path)
    lanes = "--lanes" in run_args and run_args[run_args.index("--lanes") + 1] != "1"
    lane_steps = []
    port = free_port()
    proc = subprocess.Popen(
        [tca, "run", "--live", f"127.0.0.1:{port}", "--out", out, *run_args],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        uri = f"ws://127.0.0.1:{port}"
        with connect_when_up(uri, proc) as ws:
            check(ws.subprotocol == SUBPROTOCOL, f"subprotocol {ws.subprotocol}")
            channels = handshake(ws)
            State = message_class(channels["/tca/state"])
            Metrics = message_class(channels["/tca/metrics"])
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": channels["/tca/state"]["id"]},
                {"id": 2, "channelId": channels["/tca/metrics"]["id"]},
            ]}))
            steps, metrics = [], []

            def state_or_metrics(sub, log_time, payload):
                if sub == 1:
                    st = State.FromString(payload)
                    check(log_time == st.step * NS, f"log time {log_time} of step {st.step}")
                    check(st.step < len(dump), f"step {st.step} beyond the reference dump")
                    x = positions(st.cells, st.first_position, list(st.gap))
                    check(x == dump[st.step][0], f"positions differ at step {st.step}")
                    check(list(st.speed) == dump[st.step][1], f"speeds differ at step {st.step}")
                    # Several road lanes: each vehicle's road lane (field
                    # 10), vehicles in identity order as in the dump.
                    check(list(st.lane) == dump[st.step][5], f"road lanes differ at step {st.step}")
                    check(bool(st.lane) == lanes, f"road lanes {'missing' if lanes else 'given'} at step {st.step}")
                    # An open road of several road lanes (version 7): each
                    # vehicle's identity, as the dump gives it.
                    if st.open and st.lane:
                        check(list(st.id) == dump[st.step][2], f"identities differ at step {st.step}")
                        check(list(st.exit_id) == dump[st.step][8], f"leavers differ at step {st.step}")
                    if lanes:
                        lane_steps.append(st.step)
                    steps.append(st.step)
                elif sub == 2:
                    metrics.append(Metrics.FromString(payload).step)
                else:
                    fail(f"subscription {sub}")
                return len(steps) >= 20 and metrics

            frames(ws, state_or_metrics)
            check(steps == sorted(set(steps)), "states out of order or repeated")
            first = steps[-1]

        # The run goes on without clients, and a new one is served too.
        with connect_when_up(uri, proc) as ws:
            channels = handshake(ws)
            Cloud = message_class(channels["/tca/ring"])
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 7, "channelId": channels["/tca/ring"]["id"]}]}))
            clouds = []

            def cloud(sub, log_time, payload):
                check(sub == 7, f"subscription {sub}")
                pc = Cloud.FromString(payload)
                step = log_time // NS
                check(pc.point_stride == 24 and len(pc.data) == 24 * len(dump[step][0]),
                      "point cloud size")
                clouds.append(step)
                return len(clouds) >= 3

            frames(ws, cloud)
            check(clouds[0] > first, "the second client got steps older than the first's")
        check(proc.poll() is None, "the run ended while clients came and went")
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            fail("the run did not stop on SIGINT")
        check(proc.returncode != 0 and "interrupted at step" in err, f"exit {proc.returncode}: {err}")
        lanes_said = f" with road lanes ({len(lane_steps)} states)" if lanes else ""
        print(f"ok: {len(steps)} states from step {steps[0]}{lanes_said}, {len(clouds)} point clouds, "
              f"stopped by SIGINT")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


if __name__ == "__main__":
    main()
