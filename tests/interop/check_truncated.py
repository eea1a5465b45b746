"""Reads what a hard-killed `tca run --out` left behind, as a reader with
no summary or footer to rely on must: record by record, up to the first
incomplete record.

usage: check_truncated.py RECORDING [MIN_STATES]

Every state read must be complete and valid, and the steps must run
0, 1, 2, ... without a hole.
"""

import sys

from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message
from mcap_protobuf.decoder import DecoderFactory
from mcap.exceptions import McapError

from common import check, positions


def main():
    path = sys.argv[1]
    least = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    channels, schemas, steps = {}, {}, []
    factory = DecoderFactory()
    decoder = None
    error = None
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(record, Channel):
                    channels[record.id] = record
                elif hasattr(record, "data") and hasattr(record, "encoding") and hasattr(record, "name") and not isinstance(record, Message):
                    schemas[record.id] = record
                elif isinstance(record, Message):
                    ch = channels[record.channel_id]
                    if ch.topic != "/tca/state":
                        continue
                    if decoder is None:
                        decoder = factory.decoder_for(ch.message_encoding, schemas[ch.schema_id])
                    st = decoder(record.data)
                    x = positions(st.cells, st.first_position, list(st.gap))
                    check(len(x) == len(st.speed), "gap and speed counts differ")
                    steps.append(st.step)
        except (McapError, EOFError, ValueError) as e:
            error = e
    check(steps == list(range(len(steps))), "state steps have holes")
    check(len(steps) >= least, f"only {len(steps)} states readable")
    print(f"ok: {path}: {len(steps)} complete states readable after the kill "
          f"(stopped at: {type(error).__name__ if error else 'end of file'})")


if __name__ == "__main__":
    main()
