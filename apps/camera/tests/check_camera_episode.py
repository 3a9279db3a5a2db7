#!/usr/bin/env python3
"""Check an episode recorded with cameras, with readers nobody here wrote:
Python's `mcap` (seeking reader), `mcap-ros2-support` (the ROS 2 CDR
decoder, from the schemas in the file) and Pillow (the JPEGs).

    check_camera_episode.py EPISODE.mcap COLLECTOR_BIN CAMERA [CAMERA ...]

For each camera:
1. its image, info and status channels are there, with the standard
   sensor_msgs schemas for the image and the calibration;
2. every image decodes as a JPEG of the size its CameraInfo gives, in the
   camera's optical frame, and the capture stamps rise strictly;
3. between two consecutive status messages recorded in the episode, the
   images recorded with stamps in (first, second] are exactly the frames
   the camera says it published in between: nothing was lost between the
   camera and the file; and frames published + dropped account for every
   frame time the camera's clock passed;
4. the camera kept its rate: the frame times between the first and the
   last status match rate × elapsed time within 2 frames;
5. the episode's own cadence report (metadata openarm.episode_end) counts
   the same number of images as the reader;
6. the frame tree (`tf`, foxglove_msgs/FrameTransforms) is recorded, and
   each message places every camera's optical frame and both followers' tools;
7. `collector info --json`'s sync report agrees with the same figures
   computed here from the decoded stamps: frames, unmatched frames (a
   follower state farther than the tolerance), the median offset, the
   frames the camera dropped, and none lost between camera and file.
"""
import bisect
import collections
import io
import json
import subprocess
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image

path, collector, cameras = sys.argv[1], sys.argv[2], sys.argv[3:]
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print(f"FAIL {what}")


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    summary = reader.get_summary()
    schemas = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    by_topic = collections.defaultdict(list)
    for _schema, channel, message, ros in reader.iter_decoded_messages(log_time_order=True):
        by_topic[channel.topic].append((message.log_time, ros))
    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}

reported = {s["topic"]: s["messages"] for s in json.loads(metadata.get("openarm.episode_end", {}).get("streams", "[]"))}
prefix = next((t.rsplit("/arm/", 1)[0] for t in by_topic if "/arm/" in t), None)
check(prefix is not None, "the episode has arm streams")
for cam in cameras:
    image_t, info_t, status_t = (f"{prefix}/camera/{cam}/{k}" for k in ("image", "info", "status"))
    check(schemas.get(image_t) == "sensor_msgs/msg/CompressedImage", f"{cam}: image schema {schemas.get(image_t)}")
    check(schemas.get(info_t) == "sensor_msgs/msg/CameraInfo", f"{cam}: info schema {schemas.get(info_t)}")
    check(schemas.get(status_t) == "openarm_msgs/msg/CameraStatus", f"{cam}: status schema {schemas.get(status_t)}")
    images = [m for _l, m in by_topic.get(image_t, [])]
    infos = [m for _l, m in by_topic.get(info_t, [])]
    statuses = [m for _l, m in by_topic.get(status_t, [])]
    if not (images and infos and len(statuses) >= 2):
        check(False, f"{cam}: {len(images)} images, {len(infos)} infos, {len(statuses)} statuses")
        continue
    width, height = infos[0].width, infos[0].height
    bad = 0
    for i, m in enumerate(images):
        try:
            img = Image.open(io.BytesIO(bytes(m.data)))
            img.load()
            ok = img.format == "JPEG" and img.size == (width, height) and m.format == "jpeg"
        except Exception as e:  # noqa: BLE001 - count every broken image
            print(f"FAIL {cam} image {i}: {type(e).__name__}: {e}")
            ok = False
        bad += not ok
        check(m.header.frame_id == f"{cam}_optical", f"{cam} image {i}: frame {m.header.frame_id}")
    check(bad == 0, f"{cam}: {bad} of {len(images)} images do not decode as {width}x{height} JPEG")
    stamps = [stamp_ns(m.header) for m in images]
    check(all(b > a for a, b in zip(stamps, stamps[1:])), f"{cam}: capture stamps rise")
    for a, b in zip(statuses, statuses[1:]):
        lo, hi = stamp_ns(a.header), stamp_ns(b.header)
        got = sum(1 for s in stamps if lo < s <= hi)
        want = b.frames_published - a.frames_published
        check(got == want, f"{cam}: {got} images recorded between two statuses, the camera published {want}")
        passed = b.last_frame_seq - a.last_frame_seq
        counted = (b.frames_published - a.frames_published) + (b.frames_dropped - a.frames_dropped)
        check(passed == counted, f"{cam}: {passed} frame times passed, {counted} published or dropped")
    first, last = statuses[0], statuses[-1]
    elapsed_s = (stamp_ns(last.header) - stamp_ns(first.header)) / 1e9
    frames = last.last_frame_seq - first.last_frame_seq
    check(abs(frames - first.rate_hz * elapsed_s) <= 2,
          f"{cam}: {frames} frame times in {elapsed_s:.3f} s at {first.rate_hz} Hz")
    dropped = last.frames_dropped - first.frames_dropped
    check(reported.get(image_t) == len(images),
          f"{cam}: the cadence report counts {reported.get(image_t)} images, the reader {len(images)}")
    print(f"{cam}: {len(images)} images {width}x{height} decoded, {dropped} dropped by the camera "
          f"in {elapsed_s:.1f} s between its statuses")

# The frame tree: the node's (each follower's links and tool) and the
# camera process's (the scene's base, each camera on its mount), joined by
# frame name.
trees = {}
for topic, want in ((f"{prefix}/tf", {"left_follower/tool", "right_follower/tool"}),
                    (f"{prefix}/camera/tf", {f"{c}_optical" for c in cameras} | {"base"})):
    check(schemas.get(topic) == "foxglove_msgs/msg/FrameTransforms", f"{topic} schema {schemas.get(topic)}")
    msgs = [m for _l, m in by_topic.get(topic, [])]
    check(len(msgs) > 0, f"{topic}: frame trees recorded")
    for i, m in enumerate(msgs):
        children = {t.child_frame_id for t in m.transforms}
        if not want <= children:
            check(False, f"{topic} message {i}: missing {sorted(want - children)}")
            break
    trees[topic] = msgs
    print(f"{topic}: {len(msgs)} frame trees, each with {sorted(want)}")
placed = {"world"} | {t.child_frame_id for msgs in trees.values() for msg in msgs[:1] for t in msg.transforms}
for msg in trees[f"{prefix}/camera/tf"][:1]:
    for t in msg.transforms:
        check(t.parent_frame_id in placed, f"{t.child_frame_id} hangs from {t.parent_frame_id}, which no tree places")

# 7. The sync report, recomputed from the decoded header stamps.
report = json.loads(subprocess.run([collector, "info", "--json", path], check=True,
                                   capture_output=True, text=True).stdout)
check(report.get("cameras_from") == "end metadata",
      f"the sync report comes from the episode's end metadata, not {report.get('cameras_from')!r}")
by_topic_report = {c["topic"]: c for c in report["cameras"]}
joints = [sorted(stamp_ns(m.header) for _l, m in by_topic[t])
          for t in sorted(by_topic) if "/arm/" in t and t.endswith("_follower/state")]
check(len(joints) == 2, f"two follower state streams ({len(joints)})")
for cam in cameras:
    topic = f"{prefix}/camera/{cam}/image"
    stamps = sorted(stamp_ns(m.header) for _l, m in by_topic.get(topic, []))
    offsets, unmatched = [], 0
    tolerance_ns = round(by_topic_report.get(topic, {}).get("tolerance_s", 0.005) * 1e9)
    for t in stamps:
        matched = True
        for js in joints:
            i = bisect.bisect_left(js, t)
            d = min(abs(t - js[j]) for j in (i - 1, i) if 0 <= j < len(js))
            offsets.append(d / 1e9)
            matched &= d <= tolerance_ns
        unmatched += not matched
    offsets.sort()
    # The report's percentile: index (n − 1)·p rounded half up (Python's
    # round() rounds half to even).
    p50 = offsets[int((len(offsets) - 1) * 0.5 + 0.5)]
    got = by_topic_report.get(topic)
    if got is None:
        check(False, f"{cam}: no sync report from collector info --json")
        continue
    check(got["frames"] == len(stamps), f"{cam}: sync report {got['frames']} frames, reader {len(stamps)}")
    check(got["unmatched_frames"] == unmatched,
          f"{cam}: sync report {got['unmatched_frames']} unmatched, recomputed {unmatched}")
    check(abs(got["offset_abs_p50_s"] - p50) < 1e-12,
          f"{cam}: sync report median offset {got['offset_abs_p50_s']}, recomputed {p50}")
    statuses = sorted((m for _l, m in by_topic.get(f"{prefix}/camera/{cam}/status", [])),
                      key=lambda m: stamp_ns(m.header))
    if len(statuses) >= 2:
        dropped = statuses[-1].frames_dropped - statuses[0].frames_dropped
        check(got["dropped_by_camera"] == dropped,
              f"{cam}: sync report {got['dropped_by_camera']} dropped by the camera, its statuses say {dropped}")
        check(got["lost_in_transit"] == 0, f"{cam}: sync report {got['lost_in_transit']} lost in transit")
print("sync report: frames, unmatched frames and median offsets agree with the recomputation")

if failures:
    print(f"{len(failures)} failures")
    sys.exit(1)
print("all camera episode checks passed")
