#!/usr/bin/env bash
# Training speed side by side: `policy bench train` (candle, release) and
# its PyTorch mirror (apps/policy/benches/train_pytorch.py: the same
# network, data, objective and optimiser), both on one thread pinned to the
# same core, alternated ROUNDS times so that both see the same machine; the
# ratio of the medians per head. Needs PyTorch (`pip install torch`); not
# run in CI.
#
#   scripts/train-vs-pytorch.sh                # 5 rounds of 300 steps
#   scripts/train-vs-pytorch.sh ROUNDS STEPS
#   scripts/train-vs-pytorch.sh --write ...    # also write the figures into
#                                              # apps/policy/README.md (clean
#                                              # tree only: they name the commit)
#
# It shares its release build with scripts/figures.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
write=false
if [[ ${1:-} == --write ]]; then
  write=true
  shift
fi
case "${1:-}" in -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d'; exit 0 ;; esac
rounds=${1:-5}
steps=${2:-300}
[[ $rounds =~ ^[1-9][0-9]*$ && $steps =~ ^[1-9][0-9]*$ ]] || {
  echo "train-vs-pytorch: ROUNDS and STEPS must be positive numbers (got '$rounds' '$steps'; --help)" >&2
  exit 2
}
python=${PYTHON:-python3}
if ! torch=$("$python" -c 'import torch; print(torch.__version__)' 2>/dev/null); then
  echo "train-vs-pytorch: PyTorch is not installed for $python (pip install torch; PYTHON=... picks another interpreter)" >&2
  exit 2
fi
if $write && [[ -n $(git status --porcelain --untracked-files=no) ]]; then
  echo "train-vs-pytorch: commit your changes first: the figures name the commit they measured" >&2
  exit 1
fi
echo "train-vs-pytorch: building (bench profile, shared with scripts/figures.sh)" >&2
cargo build --profile bench --workspace --bins -q
bin=${CARGO_TARGET_DIR:-target}/release
core=0
pin=()
command -v taskset >/dev/null && pin=(taskset -c "$core")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for round in $(seq "$rounds"); do
  echo "train-vs-pytorch: round $round of $rounds" >&2
  "${pin[@]}" "$bin/policy" --json --threads 1 bench train --steps "$steps" >>"$work/candle.jsonl"
  "${pin[@]}" "$python" apps/policy/benches/train_pytorch.py --json --threads 1 --steps "$steps" >>"$work/torch.jsonl"
done
commit=$(git rev-parse --short HEAD)
date=$(date -u '+%Y-%m-%d %H:%M UTC')
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -n 1)
machine="$cpu, $(nproc) cores"
table=$("$python" - "$work/candle.jsonl" "$work/torch.jsonl" <<'EOF'
import json, statistics, sys
def load(path):
    out = {}
    for line in open(path):
        line = line.strip()
        if line.startswith("{"):
            r = json.loads(line)
            out.setdefault(r["head"], []).append(r["steps_per_s"])
    return out
candle, torch = load(sys.argv[1]), load(sys.argv[2])
print("| head | candle steps/s (median, min–max) | PyTorch steps/s (median, min–max) | candle / PyTorch |")
print("|---|---:|---:|---:|")
for head in ("mlp", "full"):
    c, t = candle.get(head, []), torch.get(head, [])
    if not c or not t:
        sys.exit(f"no figures for the {head} head")
    mc, mt = statistics.median(c), statistics.median(t)
    print(f"| {head} | {mc:.1f} ({min(c):.1f}–{max(c):.1f}) | {mt:.1f} ({min(t):.1f}–{max(t):.1f}) | {mc / mt:.2f}× |")
EOF
)
header="\`scripts/train-vs-pytorch.sh $rounds $steps\` at commit $commit, $date, on $machine: batch 256, one thread each (\`taskset -c $core\`), $rounds alternated rounds of $steps timed steps, PyTorch $torch."
echo "$header"
echo
echo "$table"
if $write; then
  readme=apps/policy/README.md
  "$python" scripts/lib/write-block.py "$readme" train-vs-pytorch "$header

$table"
  echo "train-vs-pytorch: wrote the figures into $readme" >&2
fi
