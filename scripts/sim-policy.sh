#!/usr/bin/env bash
# Regenerate the policy the simulated lab ships (apps/policy/sim/reach/):
# the MCF-Proto full head trained on the task suite's scripted reach
# demonstrations, which scripts/run-sim.sh runs and the sim-lab whole-loop
# test (apps/policy/tests/sim_lab.rs) drives. Rerun it when the feature
# layout, the checkpoint format or the suite changes (the test then fails
# to load or to do the task), and commit the result.
#
#   scripts/sim-policy.sh            # about two minutes on two cores
set -euo pipefail
cd "$(dirname "$0")/.."
out=apps/policy/sim/reach
work=$(mktemp -d /tmp/openarm-sim-policy.XXXXXX)
trap 'rm -rf "$work"' EXIT
cargo build -q --release -p policy
policy=target/release/policy
"$policy" demos --datasets "$work" --name reach --tasks reach --per-task 150 --seed 1
cat >"$work/train.toml" <<'EOF'
head = "full"
seed = 0
steps = 4000
warmup_steps = 400
checkpoint_every = 4000
validation_every_nth_episode = 0
EOF
"$policy" train "$work/reach" --config "$work/train.toml" --out "$work/ckpt"
"$policy" eval "$work/ckpt" --perturbations nominal --rollouts 50 | tee "$work/eval.txt"
rm -rf "$out"
mkdir -p "$out"
# What `policy run` loads: the weights and checkpoint.json (no optimiser
# state, no curves: nothing resumes from here).
cp "$work/ckpt/checkpoint.json" "$work/ckpt/model.safetensors" "$out/"
{
    echo "Written by scripts/sim-policy.sh at commit $(git rev-parse --short HEAD), $(date -u '+%Y-%m-%d %H:%M UTC'), on $(uname -m)."
    echo "Nominal success in the task suite (policy eval --perturbations nominal --rollouts 50):"
    echo
    sed 's/^/    /' "$work/eval.txt"
} >"$out/PROVENANCE.txt"
echo "sim-policy: wrote $out"
