"""Oracle for `semloc inspect`: per-channel topic, schema name, message
encoding, schema encoding and message count, as the reference mcap reader
sees them (one JSON line per channel)."""
import json
import sys
from collections import Counter

from mcap.reader import make_reader

with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    counts = Counter(channel.id for _, channel, _ in reader.iter_messages())
    for cid, ch in sorted(summary.channels.items()):
        schema = summary.schemas.get(ch.schema_id)
        print(json.dumps({"id": cid, "topic": ch.topic, "schema": schema.name if schema else "", "encoding": ch.message_encoding,
                          "schema_encoding": schema.encoding if schema else "", "count": counts[cid]}))
