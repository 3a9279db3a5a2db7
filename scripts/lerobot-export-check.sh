#!/usr/bin/env bash
# `collector export --format lerobot-v3` on a real recording, checked with
# tools nobody here wrote. A simulated session in teleop (openarm-node
# --sim with its scripted operator, openarm-camera --sim with three
# cameras, collector record) records two episodes of two tasks; the export
# is then read by pyarrow, pandas, Hugging Face `datasets` (as
# LeRobotDataset loads it) and PyAV, and its rows and frames are compared
# with the source MCAP read by Python's mcap
# (apps/collector/tests/check_lerobot_export.py).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/lib/test-build.sh
source scripts/lib/sim-session.sh
# Hugging Face datasets: its cache in the work folder, and never the network
# (the Hub is not reachable from CI; nothing here needs it).
export HF_HOME="$work/hf" HF_DATASETS_OFFLINE=1 HF_HUB_OFFLINE=1
start_sim_cameras lrx
# Teleop: the followers track the scripted operator's leaders, so the
# cameras see motion (the frame-choice check needs frames that differ).
"$bin/openarm-node" --robot lrx request teleop --node "$endpoint" --timeout-secs 30
record() {
    "$bin/collector" record --robot lrx --node "$endpoint" --datasets-dir "$work" --dataset demo --reset-secs 0 \
        --start "$1" --duration-secs "$2" 2>>"$work/collector.log" || { cat "$work/collector.log"; exit 1; }
}
record "pick up the cube" 4
record "put the cube down" 3
stop_sim
"$bin/collector" export --format lerobot-v3 "$work/demo" "$work/lerobot" | tail -1
python3 apps/collector/tests/check_lerobot_export.py "$work/lerobot" "$work/demo" --expect-motion
