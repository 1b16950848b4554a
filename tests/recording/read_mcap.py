"""Reads a gateway recording with the `mcap` package from PyPI (Foxglove's own Python
reader, nothing of ours), as a script looking at a run would. Used by
gateway/tests/recording.rs.

    python read_mcap.py FILE [--killed]

A finished file is read through its summary (make_reader: channels, schemas, statistics,
metadata); a file whose writer was killed has no summary or footer, so --killed reads it
record by record from the start (StreamReader) until the cut-off. Each /telemetry message
is checked against its channel's JSON Schema (jsonschema), and a ROS 2 channel (cdr with
a ros2msg schema) is decoded as ROS tools decode it (mcap_ros2). Prints one JSON object.
"""

import json
import sys

import jsonschema
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory


def mavlink_summary(packets):
    """The /mavlink channel by direction and name, each packet decoded again by pymavlink and
    compared with our decoding: id, name, system id and every numeric field."""
    from pymavlink.dialects.v20 import common

    names = {}
    mismatches = []
    for p in packets:
        names.setdefault(p["direction"], {}).setdefault(p["name"], 0)
        names[p["direction"]][p["name"]] += 1
        decoded = common.MAVLink(None).parse_buffer(bytes.fromhex(p["packet"])) or []
        if len(decoded) != 1:
            mismatches.append(f"{p['name']}: pymavlink decoded {len(decoded)} messages")
            continue
        m = decoded[0]
        if (m.get_msgId(), m.get_type(), m.get_srcSystem()) != (p["message_id"], p["name"], p["system_id"]):
            mismatches.append(f"{p['name']}: pymavlink reads {m.get_type()} from {m.get_srcSystem()}")
            continue
        for field in m.get_fieldnames():
            ours, theirs = p["message"].get(field), getattr(m, field)
            if isinstance(ours, (int, float)) and not isinstance(ours, bool) and abs(ours - theirs) > 1e-6 * max(1, abs(theirs)):
                mismatches.append(f"{p['name']}.{field}: ours {ours}, pymavlink {theirs}")
    return {"by_direction": names, "decoded_by_pymavlink": len(packets) - len(mismatches), "mismatches": mismatches[:5]}


def main():
    path, killed = sys.argv[1], "--killed" in sys.argv
    schemas, channels, metadata, messages = {}, {}, {}, []
    cut_off = None
    with open(path, "rb") as f:
        if killed:
            try:
                for record in StreamReader(f, skip_magic=False).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message) and channels[record.channel_id].message_encoding == "json":
                        messages.append((channels[record.channel_id], record))
            except Exception as e:  # noqa: BLE001 - the kill cuts a record or chunk anywhere
                # (a short read, a truncated compressed chunk): whatever the reader raises at
                # the tail is the cut-off; the caller checks how much came before it.
                cut_off = type(e).__name__
            summary = None
        else:
            reader = make_reader(f)
            summary = reader.get_summary()
            schemas, channels = summary.schemas, summary.channels
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            messages = [(c, m) for _, c, m in reader.iter_messages() if c.message_encoding == "json"]
            f.seek(0)
            ros = make_reader(f, decoder_factories=[DecoderFactory()])
            ros_topics = [c.topic for c in channels.values() if c.message_encoding == "cdr"]
            odometry = [(c.topic, d) for _, c, _, d in ros.iter_decoded_messages(topics=ros_topics)] if ros_topics else []

    by_topic = {}
    for channel, m in messages:
        by_topic.setdefault(channel.topic, []).append(json.loads(m.data))
    telemetry = by_topic.get("/telemetry", [])
    schema_of = {c.topic: schemas[c.schema_id] for c in channels.values()}
    invalid = []
    for topic, values in by_topic.items():
        validator = jsonschema.Draft202012Validator(json.loads(schema_of[topic].data))
        invalid += [f"{topic}: {e.message}" for v in values[:50] + values[-50:] for e in validator.iter_errors(v)]
    seqs = [t["seq"] for t in telemetry if "seq" in t]  # a simulated run has no ticks
    out = {
        "channels": sorted((c.topic, c.message_encoding, schema_of[c.topic].name, schema_of[c.topic].encoding)
                           for c in channels.values()),
        "counts": {topic: len(v) for topic, v in by_topic.items()},
        "statistics": summary.statistics.message_count if summary else None,
        "metadata": metadata,
        "telemetry_gaps": sorted({b - a for a, b in zip(seqs, seqs[1:])}),
        "first_seq": seqs[0] if seqs else None,
        "last": telemetry[-1] if telemetry else None,
        "driving_last": next((t for t in reversed(telemetry) if t.get("mode") in ("tracking", "finished")), None),
        "invalid": invalid[:5],
        "transitions": [(t["from"], t["to"], t["reason"]) for t in by_topic.get("/transitions", [])],
        "events": [e["event"] + ":" + (e.get("command") or e.get("request", {}).get("kind") or "")
                   for e in by_topic.get("/events", []) if e["event"] != "teleop"],
        "cut_off": cut_off,
    }
    if "/mavlink" in by_topic:
        out["mavlink"] = mavlink_summary(by_topic["/mavlink"])
    if "/can" in by_topic:
        out["can_ids"] = sorted({f["id"] for f in by_topic["/can"]})
    if not killed:
        out["odometry"] = {
            "count": len(odometry),
            "topics": sorted({t for t, _ in odometry}),
            "last_xy": [odometry[-1][1].pose.pose.position.x, odometry[-1][1].pose.pose.position.y] if odometry else None,
            "frames": sorted({(d.header.frame_id, d.child_frame_id) for _, d in odometry}),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
