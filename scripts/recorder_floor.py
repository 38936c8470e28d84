#!/usr/bin/env python3
"""How small can a lossless recording of these topics be?

Reads an MCAP written by levsim-recorder with the official `mcap` reader, collects every
numeric field of the 5 kHz topics as a column of float64 (one column per field, in time
order, the layout that compresses best), and compresses each column with xz at its
strongest preset and with its first differences. The smaller of the two, summed over
the columns, is an estimate of the information in the full-precision values: no
encoding of them, JSON or binary, gets much below it.

usage: scripts/recorder_floor.py FILE.mcap
"""
import json
import lzma
import struct
import sys
from collections import defaultdict

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def flatten(prefix, v, out):
    if isinstance(v, bool):
        out[prefix].append(float(v))
    elif isinstance(v, (int, float)):
        out[prefix].append(float(v))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            flatten(f"{prefix}[{i}]", x, out)
    elif isinstance(v, dict):
        for k, x in v.items():
            flatten(f"{prefix}.{k}", x, out)


def payload(factory, decoders, schema, channel, data):
    """A message as a dict of its fields, from JSON or protobuf."""
    if channel.message_encoding == "json":
        return json.loads(data)
    if channel.id not in decoders:
        decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
    msg = decoders[channel.id](data)
    return {
        f.name: v if isinstance(v, (int, float)) else list(v)
        for f in msg.DESCRIPTOR.fields
        for v in [getattr(msg, f.name)]
    }


def packed(values):
    return struct.pack(f"<{len(values)}d", *values)


def column_bytes(values):
    raw = lzma.compress(packed(values), preset=9 | lzma.PRESET_EXTREME)
    diff = [values[0]] + [b - a for a, b in zip(values, values[1:])]
    dif = lzma.compress(packed(diff), preset=9 | lzma.PRESET_EXTREME)
    return min(len(raw), len(dif))


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    path = sys.argv[1]
    cols = defaultdict(lambda: defaultdict(list))
    t_first, t_last = None, None
    with open(path, "rb") as f:
        factory, decoders = DecoderFactory(), {}
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic.startswith("/viz") or channel.topic in ("/status", "/events"):
                continue
            data = payload(factory, decoders, schema, channel, message.data)
            flatten("", data, cols[channel.topic])
            t = message.log_time
            t_first = t if t_first is None else min(t_first, t)
            t_last = t if t_last is None else max(t_last, t)
    seconds = max((t_last - t_first) * 1e-9, 1e-9)
    total = 0
    for topic in sorted(cols):
        b = sum(column_bytes(v) for v in cols[topic].values())
        total += b
        n = len(next(iter(cols[topic].values())))
        print(f"{topic:<12} {len(cols[topic]):3d} fields  {n:7d} msgs  {b / seconds / 1e6:.3f} MB/s")
    print(f"{'total':<12} {total / seconds / 1e6:.3f} MB/s over {seconds:.2f} s (file: ", end="")
    import os

    print(f"{os.path.getsize(path) / seconds / 1e6:.3f} MB/s)")


if __name__ == "__main__":
    main()
