#!/usr/bin/env python3
"""Check an MCAP recording with the official Python reader (pip install mcap==1.6.0
mcap-protobuf-support==0.6.0).

Prints one JSON object:
  {"counts": {topic: n}, "truncated": bool, "error": str|null,
   "summary_counts": {topic: n}|null, "bad_json": n, "bad_messages": n,
   "schemas": {topic: schema_encoding}, "encodings": {topic: message_encoding}}

Messages are streamed with NonSeekingReader(...).iter_messages(log_time_order=False), which
also recovers the complete chunks of a truncated file (a file whose recorder was killed).
For a complete file, summary_counts are the statistics of the summary section (seeking
reader); they must equal counts. Every message is decoded: `json` ones with json.loads,
`protobuf` ones with the official protobuf decoder and the channel's FileDescriptorSet.
bad_messages counts the messages that did not decode (bad_json is the same count, kept for
older callers).
Exit status: 0 if the file was read (even truncated), 1 if nothing could be read.
"""
import json
import sys

from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory


def decode(factory, decoders, schema, channel, data):
    """One message through the decoder its channel's encoding calls for."""
    if channel.message_encoding == "json":
        return json.loads(data)
    key = channel.id
    if key not in decoders:
        decoders[key] = factory.decoder_for(channel.message_encoding, schema)
    if decoders[key] is None:
        raise ValueError(f"no decoder for {channel.message_encoding}")
    return decoders[key](data)


def stream_counts(path):
    counts, schemas, encodings, bad, error = {}, {}, {}, 0, None
    factory, decoders = DecoderFactory(), {}
    with open(path, "rb") as f:
        try:
            for schema, channel, message in NonSeekingReader(f).iter_messages(
                log_time_order=False
            ):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                schemas[channel.topic] = schema.encoding if schema else ""
                encodings[channel.topic] = channel.message_encoding
                try:
                    decode(factory, decoders, schema, channel, message.data)
                except Exception:
                    bad += 1
        except Exception as e:  # a truncated file ends with a reader error
            error = f"{type(e).__name__}: {e}"
    return counts, schemas, encodings, bad, error


def summary_counts(path):
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:
        return None
    if summary is None or summary.statistics is None:
        return None
    by_id = {cid: ch.topic for cid, ch in summary.channels.items()}
    return {
        by_id[cid]: n
        for cid, n in summary.statistics.channel_message_counts.items()
        if cid in by_id
    }


def main():
    if len(sys.argv) != 2:
        print("usage: check_mcap.py FILE.mcap", file=sys.stderr)
        return 2
    path = sys.argv[1]
    counts, schemas, encodings, bad, error = stream_counts(path)
    result = {
        "counts": counts,
        "truncated": error is not None,
        "error": error,
        "summary_counts": summary_counts(path),
        "bad_json": bad,
        "bad_messages": bad,
        "schemas": schemas,
        "encodings": encodings,
    }
    print(json.dumps(result, sort_keys=True))
    return 0 if counts or error is None else 1


if __name__ == "__main__":
    sys.exit(main())
