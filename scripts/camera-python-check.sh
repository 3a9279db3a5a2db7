#!/usr/bin/env bash
# A simulated session with three cameras recorded with the real binaries
# (openarm-node --sim, openarm-camera --sim, collector record), its episode
# checked with readers nobody here wrote: Python's mcap and
# mcap-ros2-support decode every message, Pillow decodes every image
# (apps/camera/tests/check_camera_episode.py), which also recomputes the
# sync report of `collector info --json` from the decoded stamps.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib/test-build.sh
source scripts/lib/sim-session.sh
start_sim_cameras pycam
"$bin/collector" record --robot pycam --node "$endpoint" --datasets-dir "$work" --dataset cams --reset-secs 0 \
    --start "three cameras" --duration-secs 5 2>"$work/collector.log" || { cat "$work/collector.log"; exit 1; }
python3 apps/camera/tests/check_camera_episode.py "$work/cams/episode_000000.mcap" "$bin/collector" \
    scene left_wrist right_wrist
"$bin/collector" validate "$work/cams/episode_000000.mcap" >/dev/null
# The episode's camera sync report (capture stamps against the joint states).
"$bin/collector" info "$work/cams/episode_000000.mcap" | sed -n '/^cameras/,$p'
