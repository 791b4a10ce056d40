#!/usr/bin/env python3
"""Reads a momac recording with the Python `mcap` and `mcap-protobuf-support` packages
(what a user studying a session in Python would use) and checks it against what the Rust
side expects: channel names, schema names and encodings, message encodings, per-topic counts
and one decoded image.

    check_mcap.py FILE.mcap EXPECTED.json

EXPECTED.json: {"channels": {topic: [schema_name, schema_encoding, message_encoding]},
                "counts": {topic: n}, "image": {"topic": t, "width": w, "height": h,
                "first_bytes": [..], "len": n}}
Prints one line per check; exits 1 on the first mismatch.
"""

import json
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def main():
    path, expected_path = sys.argv[1], sys.argv[2]
    with open(expected_path) as f:
        expected = json.load(f)

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            fail(f"{path}: no summary section (file not finished?)")
        schemas = summary.schemas
        channels = {c.topic: c for c in summary.channels.values()}
        for topic, (schema_name, schema_encoding, message_encoding) in expected["channels"].items():
            c = channels.get(topic)
            if c is None:
                fail(f"{topic}: no such channel (have {sorted(channels)})")
            s = schemas.get(c.schema_id)
            got = (s.name if s else "", s.encoding if s else "", c.message_encoding)
            if got != (schema_name, schema_encoding, message_encoding):
                fail(f"{topic}: schema/encodings {got}, expected {(schema_name, schema_encoding, message_encoding)}")
        print(f"ok channels: {len(expected['channels'])} topics with their schemas and encodings")

        counts = Counter()
        for _schema, channel, _message in reader.iter_messages():
            counts[channel.topic] += 1
        for topic, n in expected["counts"].items():
            if counts[topic] != n:
                fail(f"{topic}: {counts[topic]} messages, expected {n}")
        print(f"ok counts: {dict(sorted(expected['counts'].items()))}")

        image = expected["image"]
        for _schema, _channel, _message, decoded in reader.iter_decoded_messages(topics=[image["topic"]]):
            if (decoded.width, decoded.height, decoded.encoding) != (image["width"], image["height"], "mono8"):
                fail(f"{image['topic']}: {decoded.width}x{decoded.height} {decoded.encoding}")
            data = bytes(decoded.data)
            if len(data) != image["len"] or list(data[: len(image["first_bytes"])]) != image["first_bytes"]:
                fail(f"{image['topic']}: {len(data)} bytes starting {list(data[:8])}, expected {image['len']} starting {image['first_bytes'][:8]}")
            print(f"ok image: {decoded.width}x{decoded.height} mono8, {len(data)} bytes as recorded")
            break
        else:
            fail(f"{image['topic']}: no message")

        for _schema, channel, message in reader.iter_messages(topics=["/vision/estimate"]):
            json.loads(message.data)  # JSON messages parse with the standard library
            break
    print("ok")


if __name__ == "__main__":
    main()
