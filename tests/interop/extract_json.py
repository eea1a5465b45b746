"""Writes the messages of a JSON-encoded tca recording as JSON lines, one
file per topic, plus each channel's embedded JSON Schema, for
validate_json.js.

usage: extract_json.py RECORDING OUTDIR
"""

import json
import os
import sys

from mcap.reader import make_reader

from common import check


def main():
    path, out = sys.argv[1], sys.argv[2]
    os.makedirs(out, exist_ok=True)
    files = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            check(channel.message_encoding == "json", f"{channel.topic} is {channel.message_encoding}")
            check(schema.encoding == "jsonschema", f"{schema.name} schema is {schema.encoding}")
            name = channel.topic.strip("/").replace("/", "_")
            if name not in files:
                with open(os.path.join(out, name + ".schema.json"), "wb") as s:
                    s.write(schema.data)
                files[name] = open(os.path.join(out, name + ".jsonl"), "w")
            json.loads(message.data)
            files[name].write(message.data.decode() + "\n")
    for fh in files.values():
        fh.close()
    print(f"ok: {path}: extracted {sorted(files)}")


if __name__ == "__main__":
    main()
