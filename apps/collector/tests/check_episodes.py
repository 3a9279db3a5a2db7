#!/usr/bin/env python3
"""Check episodes written by the collector with readers nobody here wrote:
Python's `mcap` (seeking and non-seeking readers) and `mcap-ros2-support`.

    check_episodes.py FINISHED.mcap KILLED.mcap.part COLLECTOR_BIN WORKDIR NODE_DROPPED

1. The finished episode: the seeking reader reads the summary; every
   message of every channel decodes from its ros2msg schema; counts agree
   with the summary; every arm stream's seq rises strictly, and what it
   skips is no more than the snapshots the node says it dropped
   (NODE_DROPPED, from its final counters: a starved machine) and exactly
   what the episode's own cadence report says is missing; the metadata
   records are there.
2. The file a kill -9 left: the non-seeking reader reads a prefix (every
   complete chunk) before it stops; `collector recover` turns it into a
   file the seeking reader reads whole, with the same messages.
3. 100 random truncations of the finished episode (seeded): the
   non-seeking reader never crashes, and each recovers to a file the
   seeking reader decodes whole, holding exactly the prefix it read.
"""
import collections
import io
import json
import os
import random
import subprocess
import sys

from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory

finished, killed, collector, workdir, node_dropped = sys.argv[1:6]
node_dropped = int(node_dropped)
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print(f"FAIL {what}")


def decode_all(path):
    """Every message through the seeking reader and the ROS 2 decoder."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        counts = collections.Counter()
        decoded = []
        for schema, channel, message, ros in reader.iter_decoded_messages(log_time_order=False):
            counts[channel.topic] += 1
            decoded.append((channel.topic, schema.name, message.log_time, ros))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, counts, decoded, metadata


def prefix_non_seeking(data):
    """Messages the non-seeking reader yields before it stops, and why it stopped."""
    got = []
    try:
        for _schema, channel, message in NonSeekingReader(io.BytesIO(data)).iter_messages(log_time_order=False):
            got.append((channel.topic, message.log_time, bytes(message.data)))
        return got, None
    except Exception as e:  # noqa: BLE001 - a broken tail is expected; a crash of the process is not
        return got, type(e).__name__


# 1. The finished episode.
summary, counts, decoded, metadata = decode_all(finished)
check(summary is not None and summary.statistics is not None, "finished: summary and statistics")
for cid, ch in summary.channels.items():
    schema = summary.schemas[ch.schema_id]
    check(ch.message_encoding == "cdr", f"{ch.topic}: message encoding {ch.message_encoding}")
    check(schema.encoding == "ros2msg", f"{ch.topic}: schema encoding {schema.encoding}")
    check(counts[ch.topic] == summary.statistics.channel_message_counts.get(cid, 0), f"{ch.topic}: counts agree")
check(len(decoded) == summary.statistics.message_count, "finished: every message decoded")
arm_topics = [t for t in counts if "/arm/" in t and t.endswith("/state")]
check(len(arm_topics) == 4, f"four arm state streams ({arm_topics})")
reported_missing = {s["topic"]: s["missing"]
                    for s in json.loads(metadata.get("openarm.episode_end", {}).get("streams", "[]"))}
for topic in arm_topics + [t for t in counts if t.endswith("/can")]:
    seqs = [ros.seq for (t, _s, _l, ros) in decoded if t == topic]
    check(all(b > a for a, b in zip(seqs, seqs[1:])), f"{topic}: seq rises strictly ({len(seqs)} messages)")
    missing = seqs[-1] - seqs[0] + 1 - len(seqs)
    check(missing <= node_dropped, f"{topic}: {missing} seqs missing, the node dropped {node_dropped} snapshots")
    check(reported_missing.get(topic) == missing,
          f"{topic}: the episode reports {reported_missing.get(topic)} missing, the reader counts {missing}")
    if missing:
        print(f"note {topic}: {missing} seqs missing, within the node's {node_dropped} dropped snapshots")
for topic, _schema, _log, ros in decoded:
    if topic in arm_topics:
        check(len(ros.position) == 8 and len(ros.name) == 8, f"{topic}: 8 joints")
        break
check("openarm.episode" in metadata and metadata["openarm.episode"].get("task") == "pick and place",
      "metadata openarm.episode with the task")
check("openarm.robot" in metadata and "config_toml" in metadata["openarm.robot"], "metadata openarm.robot")
check("openarm.episode_end" in metadata, "metadata openarm.episode_end")
print(f"finished: {len(decoded)} messages on {len(counts)} channels decoded")

# 2. The killed writer's file.
data = open(killed, "rb").read()
prefix, stopped = prefix_non_seeking(data)
check(len(prefix) > 0, "killed: the non-seeking reader reads a prefix")
try:
    with open(killed, "rb") as f:
        make_reader(f).get_summary()
    seeking = "read"
except Exception as e:  # noqa: BLE001
    seeking = type(e).__name__
print(f"killed: non-seeking reader read {len(prefix)} messages, then {stopped}; seeking reader: {seeking}")
out = os.path.join(workdir, "killed.recovered.mcap")
subprocess.run([collector, "recover", killed, "-o", out], check=True, stdout=subprocess.DEVNULL)
_s, _c, rec, _m = decode_all(out)
check(len(rec) == len(prefix), f"killed: recovered {len(rec)} messages, the prefix holds {len(prefix)}")

# 3. Random truncations.
data = open(finished, "rb").read()
rng = random.Random(11)
for i in range(100):
    cut = rng.randrange(0, len(data))
    path = os.path.join(workdir, f"cut_{i}.mcap")
    with open(path, "wb") as f:
        f.write(data[:cut])
    prefix, _stopped = prefix_non_seeking(data[:cut])
    out = os.path.join(workdir, f"cut_{i}.recovered.mcap")
    subprocess.run([collector, "recover", path, "-o", out], check=True, stdout=subprocess.DEVNULL)
    _s, _c, rec, _m = decode_all(out)
    got = [(t, l) for (t, _s2, l, _r) in rec]
    want = [(t, l) for (t, l, _d) in prefix]
    check(sorted(got) == sorted(want), f"cut at {cut}: recovered {len(got)} messages, non-seeking prefix {len(want)}")
    os.remove(path)
    os.remove(out)
print("100 truncations: each recovered to the prefix the non-seeking reader reads")

if failures:
    print(f"{len(failures)} failures")
    sys.exit(1)
print("all episode checks passed")
