"""Rewrites an MCAP recording as a bag recorded on wall time would be, with
the reference writer (mcap 1.6.0): log times moved to an epoch of 1.7e9 s
while the stamps stay on the simulation's clock, each message received 0-80
ms late (so log-time order is not stamp order). Metadata are kept.
Usage: relog_wall_clock.py IN.mcap OUT.mcap"""
import random
import sys

from mcap.reader import make_reader
from mcap.writer import Writer


def main(src, dst):
    random.seed(1)
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        summary = reader.get_summary()
        writer = Writer(f_out)
        writer.start(profile="ros2", library="semloc tests: relog_wall_clock.py")
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {cid: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata) for cid, c in summary.channels.items()}
        messages = [
            (m.log_time + 1_700_000_000_000_000_000 + random.randint(0, 80_000_000), channels[c.id], m.data)
            for _, c, m in reader.iter_messages(log_time_order=True)
        ]
        messages.sort(key=lambda x: x[0])
        for i, (t, channel, data) in enumerate(messages):
            writer.add_message(channel, t, data, t, sequence=i)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        writer.finish()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
