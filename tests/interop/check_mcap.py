#!/usr/bin/env python3
"""Decode a recording with an independent decoder and check it against what was published.

    check_mcap.py RECORDING.mcap DUMP.jsonl

RECORDING is read with the Python `mcap` reader and `mcap-ros2-support`'s CDR decoder (the
schemas come from the file itself). DUMP is `fes-recorder dump RECORDING`: every message as the
pipeline's own structs hold it. Every message of every channel must decode to the same values,
bit for bit (NaN as NaN), in the same order. Exit status 0 if so, 1 with the first difference.
"""

import json
import math
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def same(expected, got):
    """True if a dumped value and a decoded one are the same bits."""
    if isinstance(expected, list):
        return len(expected) == len(got) and all(same(e, g) for e, g in zip(expected, got))
    if isinstance(expected, str):  # non-finite float
        if expected == "NaN":
            return isinstance(got, float) and math.isnan(got)
        return got == (math.inf if expected == "inf" else -math.inf)
    if isinstance(got, float):
        return struct.pack("<d", float(expected)) == struct.pack("<d", got)
    return expected == got


def main(recording, dump):
    expected = {}
    with open(dump) as f:
        for line in f:
            o = json.loads(line)
            expected.setdefault(o["topic"], []).append(o["fields"])

    got = {}
    with open(recording, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            print(f"{recording}: no summary (unfinished file?)")
            return 1
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            if schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                print(f"{channel.topic}: schema {schema.encoding}, messages {channel.message_encoding}")
                return 1
        for _schema, channel, _message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            got.setdefault(channel.topic, []).append(decoded)

    if set(expected) != set(got):
        print(f"topics differ: dump {sorted(expected)}, decoded {sorted(got)}")
        return 1
    total = 0
    for topic, messages in expected.items():
        if len(messages) != len(got[topic]):
            print(f"{topic}: {len(messages)} messages dumped, {len(got[topic])} decoded")
            return 1
        for i, (e, g) in enumerate(zip(messages, got[topic])):
            for name, value in e.items():
                if not same(value, getattr(g, name)):
                    print(f"{topic} message {i}: {name} = {value!r} dumped, {getattr(g, name)!r} decoded")
                    return 1
        total += len(messages)
        print(f"{topic}: {len(messages)} messages identical")
    print(f"all {total} messages of {len(expected)} channels decode identically")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2]))
