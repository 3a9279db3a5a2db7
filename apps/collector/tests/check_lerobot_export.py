#!/usr/bin/env python3
"""Check a `collector export --format lerobot-v3` dataset with tools nobody
here wrote: pyarrow and pandas (the tables), Hugging Face `datasets` (the
loader LeRobotDataset uses, with the features LeRobot derives from
info.json), PyAV (every video), and Python's mcap + mcap-ros2-support +
Pillow (the source episodes, to redo the resampling independently).

    check_lerobot_export.py OUT SOURCE_DATASET [--expect-motion]

(--expect-motion: fail unless some camera saw motion, so that the
frame-choice check of 6. cannot pass on still pictures.)

1. meta/info.json: codebase_version v3.0, the totals, the features
   (dtype, shape, names; video features with their info);
2. meta/tasks.parquet read as LeRobot does (pd.read_parquet): the task
   strings are the index, task_index 0..n;
3. meta/episodes: loaded as LeRobot does (schemas unified, Dataset.from_parquet);
   indices contiguous, lengths add up, video spans at i / fps;
4. data/: every file read by pyarrow and loaded through `datasets` with
   LeRobot's features (fixed-length float32 sequences, int64 scalars);
   index 0..N-1, frame_index 0..len-1, timestamp = frame_index / fps;
5. each video, decoded with PyAV: H.264, its frame count the sum of its
   episodes' lengths, frame i at i / fps within LeRobot's 1e-4 s;
6. against the source MCAP: on the grid each episode states (its
   openarm/grid_start_unix_ns, + k / fps), observation.state and action
   equal the newest recorded state / action at or before the tick
   (float32 of the recorded f64), and each video frame looks like the
   recorded JPEG captured nearest the tick (PSNR against it, and better
   than against its neighbours where they differ);
7. meta/stats.json agrees with numpy on the data (min, max, mean, std).
"""
import bisect
import collections
import glob
import io
import json
import os
import sys

import av
import datasets
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image

out, source = sys.argv[1], sys.argv[2]
expect_motion = "--expect-motion" in sys.argv[3:]
failures = []
datasets.disable_progress_bars()


def check(cond, what):
    if not cond:
        failures.append(what)
        print(f"FAIL {what}")


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


# 1. info.json
info = json.load(open(os.path.join(out, "meta/info.json")))
check(info["codebase_version"] == "v3.0", f"codebase_version {info['codebase_version']}")
fps = info["fps"]
features = info["features"]
for key in ["timestamp", "frame_index", "episode_index", "index", "task_index", "action", "observation.state"]:
    check(key in features, f"feature {key} missing")
for key in ["frame_index", "episode_index", "index", "task_index"]:
    check(features[key]["dtype"] == "int64" and features[key]["shape"] == [1], f"{key}: {features[key]}")
video_keys = [k for k, f in features.items() if f["dtype"] == "video"]
check(len(video_keys) > 0, "no video feature")
for k in video_keys:
    f = features[k]
    check(f["names"] == ["height", "width", "channels"], f"{k} names {f['names']}")
    check(f["info"]["video.codec"] == "h264" and f["info"]["video.fps"] == fps, f"{k} info {f['info']}")
    check(f["shape"] == [f["info"]["video.height"], f["info"]["video.width"], 3], f"{k} shape {f['shape']}")
for k in ["action", "observation.state"]:
    check(len(features[k]["names"]) == features[k]["shape"][0], f"{k}: names and shape differ")

# 2. tasks, the way LeRobot's load_tasks reads them
tasks = pd.read_parquet(os.path.join(out, "meta/tasks.parquet"))
tasks.index.name = "task"
check(list(tasks["task_index"]) == list(range(len(tasks))), f"task_index {list(tasks['task_index'])}")
check(all(isinstance(t, str) for t in tasks.index), f"the task index is not the strings: {list(tasks.index)}")
check(len(tasks) == info["total_tasks"], "total_tasks")
task_of_index = {int(r.task_index): t for t, r in tasks.iterrows()}

# 3. episodes, the way LeRobot's load_episodes reads them
ep_paths = sorted(glob.glob(os.path.join(out, "meta/episodes/*/*.parquet")))
schema = pa.unify_schemas([pq.read_schema(p) for p in ep_paths], promote_options="permissive")
episodes = datasets.Dataset.from_parquet(ep_paths, features=datasets.Features.from_arrow_schema(schema))
episodes = episodes.select_columns([c for c in episodes.column_names if not c.startswith("stats/")])
eps = episodes.to_pandas()
check(len(eps) == info["total_episodes"], f"{len(eps)} episode rows, info says {info['total_episodes']}")
check(list(eps["episode_index"]) == list(range(len(eps))), "episode_index not 0..n-1")
check(int(eps["length"].sum()) == info["total_frames"], "lengths do not add up to total_frames")
check(list(eps["dataset_from_index"][1:]) == list(eps["dataset_to_index"][:-1]), "dataset index spans not contiguous")
for k in video_keys:
    for (chunk, file), group in eps.groupby([f"videos/{k}/chunk_index", f"videos/{k}/file_index"]):
        expected = 0.0
        for _, e in group.iterrows():
            check(abs(e[f"videos/{k}/from_timestamp"] - expected) < 1e-9, f"{k} episode {e.episode_index} from_timestamp")
            expected += e.length / fps
            check(abs(e[f"videos/{k}/to_timestamp"] - expected) < 1e-9, f"{k} episode {e.episode_index} to_timestamp")

# 4. data, through datasets with LeRobot's features (get_hf_features_from_features)
hf = {}
for key, ft in features.items():
    if ft["dtype"] == "video":
        continue
    if ft["shape"] == [1]:
        hf[key] = datasets.Value(dtype=ft["dtype"])
    else:
        hf[key] = datasets.Sequence(length=ft["shape"][0], feature=datasets.Value(dtype=ft["dtype"]))
data_paths = sorted(glob.glob(os.path.join(out, "data/*/*.parquet")))
for p in data_paths:
    pq.read_table(p)  # pyarrow reads it on its own
data = datasets.Dataset.from_parquet(data_paths, features=datasets.Features(hf))
check(len(data) == info["total_frames"], f"{len(data)} rows, info says {info['total_frames']}")
frame = data.with_format("numpy")[:]
check(list(frame["index"]) == list(range(len(data))), "index not 0..N-1")
for _, e in eps.iterrows():
    rows = slice(int(e.dataset_from_index), int(e.dataset_to_index))
    fi = frame["frame_index"][rows]
    check(list(fi) == list(range(int(e.length))), f"episode {e.episode_index}: frame_index")
    check((frame["episode_index"][rows] == e.episode_index).all(), f"episode {e.episode_index}: episode_index")
    ts = frame["timestamp"][rows]
    check(np.array_equal(ts, (fi / fps).astype(np.float32)), f"episode {e.episode_index}: timestamp != frame_index / fps")
    check(task_of_index[int(frame["task_index"][rows][0])] == e.tasks[0], f"episode {e.episode_index}: task")
check(frame["observation.state"].dtype == np.float32 and frame["observation.state"].shape[1] == features["observation.state"]["shape"][0],
      f"observation.state {frame['observation.state'].dtype} {frame['observation.state'].shape}")

# 5. videos, with PyAV
decoded = {}
for k in video_keys:
    for (chunk, file), group in eps.groupby([f"videos/{k}/chunk_index", f"videos/{k}/file_index"]):
        path = os.path.join(out, info["video_path"].format(video_key=k, chunk_index=chunk, file_index=file))
        with av.open(path) as container:
            stream = container.streams.video[0]
            check(stream.codec_context.name == "h264", f"{path}: codec {stream.codec_context.name}")
            frames = []
            for f in container.decode(stream):
                frames.append((float(f.pts * stream.time_base), f.to_ndarray(format="rgb24")))
        expected = int(group.length.sum())
        check(len(frames) == expected, f"{path}: {len(frames)} frames, its episodes have {expected}")
        worst = max((abs(t - i / fps) for i, (t, _) in enumerate(frames)), default=0.0)
        check(worst <= 1e-4, f"{path}: a frame {worst:.6f} s off i / fps (LeRobot's tolerance 1e-4 s)")
        h, w = features[k]["shape"][:2]
        check(all(img.shape == (h, w, 3) for _, img in frames), f"{path}: frame size")
        for _, e in group.iterrows():
            first = round(e[f"videos/{k}/from_timestamp"] * fps)
            decoded[(k, int(e.episode_index))] = [img for _, img in frames[first : first + int(e.length)]]

# 6. against the source episodes
def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 99.0 if mse == 0 else 10 * np.log10(255.0**2 / mse)


export_meta = json.load(open(os.path.join(out, "meta/openarm_export.json")))
robot = export_meta["robot"]
state_names = features["observation.state"]["names"]
arms = list(dict.fromkeys(n.split(".")[0] for n in state_names))
psnrs = []
moved = []
for _, e in eps.iterrows():
    src = e["openarm/source_file"]
    streams = collections.defaultdict(list)
    with open(src, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, ros in reader.iter_decoded_messages():
            streams[channel.topic].append(ros)
    t0 = int(e["openarm/grid_start_unix_ns"])
    n = int(e.length)
    ticks = [t0 + (k * 1_000_000_000) // fps for k in range(n)]
    rows = slice(int(e.dataset_from_index), int(e.dataset_to_index))
    for what, suffix, column in [("state", "state", "observation.state"), ("action", "action", "action")]:
        expected = np.zeros((n, len(state_names)), dtype=np.float32)
        col = 0
        for arm in arms:
            msgs = sorted(streams[f"openarm/{robot}/arm/{arm}/{suffix}"], key=lambda m: stamp_ns(m.header))
            stamps = [stamp_ns(m.header) for m in msgs]
            for k, t in enumerate(ticks):
                i = bisect.bisect_right(stamps, t) - 1
                check(i >= 0, f"episode {e.episode_index}: no {arm} {what} at or before tick {k}")
                p = np.asarray(msgs[max(i, 0)].position, dtype=np.float64).astype(np.float32)
                expected[k, col : col + len(p)] = p
            col += len(msgs[0].position)
        got = frame[column][rows]
        check(np.array_equal(got, expected), f"episode {e.episode_index}: {column} differs from the newest recorded {what} at or before each tick (max diff {np.abs(got - expected).max()})")
    for k in video_keys:
        camera = k.removeprefix("observation.images.")
        images = sorted(streams[f"openarm/{robot}/camera/{camera}/image"], key=lambda m: stamp_ns(m.header))
        stamps = [stamp_ns(m.header) for m in images]
        video = decoded[(k, int(e.episode_index))]
        jpegs = {}

        def jpeg(c):
            if c not in jpegs:
                jpegs[c] = np.asarray(Image.open(io.BytesIO(bytes(images[c].data))).convert("RGB"), dtype=np.float64)
            return jpegs[c]

        def mse(a, b):
            return float(np.mean((a.astype(np.float64) - b) ** 2))

        # Per tick: the recorded frame captured nearest it, and the error of
        # the video frame against it and against the frames one before and
        # one after (the whole episode's sum: one frame of motion shows in
        # it even where a single frame's difference drowns in the codec's).
        err = {-1: 0.0, 0: 0.0, 1: 0.0}
        motion = 0.0
        for tick_i, t in enumerate(ticks):
            j = bisect.bisect_left(stamps, t)
            cands = [c for c in (j - 1, j) if 0 <= c < len(stamps)]
            nearest = min(cands, key=lambda c: abs(stamps[c] - t))
            score = psnr(video[tick_i], jpeg(nearest))
            psnrs.append(score)
            check(score > 30.0, f"{k} episode {e.episode_index} frame {tick_i}: PSNR {score:.1f} dB against the nearest recorded frame")
            for shift in (-1, 1):
                other = min(max(nearest + shift, 0), len(images) - 1)
                err[shift] += mse(video[tick_i], jpeg(other))
            err[0] += mse(video[tick_i], jpeg(nearest))
            motion += mse(jpeg(min(nearest + 1, len(images) - 1)), jpeg(nearest))
        motion /= len(ticks)
        if motion > 2.0:
            moved.append(k)
            check(err[0] < err[-1] and err[0] < err[1],
                  f"{k} episode {e.episode_index}: the video matches a shifted recording better (squared error {err})")

# 7. stats.json against numpy
stats = json.load(open(os.path.join(out, "meta/stats.json")))
for key in ["action", "observation.state", "observation.velocity", "observation.effort"]:
    x = frame[key].astype(np.float64)
    for stat, fn in [("min", np.min), ("max", np.max), ("mean", np.mean), ("std", np.std)]:
        check(np.allclose(stats[key][stat], fn(x, axis=0), rtol=1e-9, atol=1e-9), f"stats {key} {stat}")
    check(stats[key]["count"] == [len(x)], f"stats {key} count")
    check(np.allclose(stats[key]["q50"], np.quantile(x, 0.5, axis=0), atol=1e-9), f"stats {key} q50")
for k in video_keys:
    check(np.array(stats[k]["mean"]).shape == (3, 1, 1), f"stats {k} mean shape")

if expect_motion:
    check(len(moved) > 0, "no camera saw motion: the frame-choice check did not run (were the arms in teleop?)")

if failures:
    print(f"{len(failures)} failures")
    sys.exit(1)
print(
    f"lerobot export ok: {info['total_episodes']} episodes, {info['total_frames']} frames at {fps} fps, "
    f"{len(video_keys)} videos decoded by PyAV (frame times within 1e-4 s), states and actions equal to the "
    f"recording's at every tick, video frames vs nearest recorded JPEG: PSNR min {min(psnrs):.1f} dB, "
    f"median {np.median(psnrs):.1f} dB; frame choice checked on {len(moved)} moving camera streams"
)
