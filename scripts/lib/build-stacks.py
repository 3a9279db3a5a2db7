"""The cold build's compile time by stack, from a `cargo --timings` report.

python3 scripts/lib/build-stacks.py TIMINGS_HTML CPU_SECS WALL_SECS

Each compiled unit (a crate's library, build script, test or binary) is
charged to the stack that alone pulls it in (zenoh, the console's egui
family, candle, ...), to the workspace's own crates, or to "shared" when
several stacks (or the workspace directly) need it. Prints Markdown.
"""
import collections
import json
import re
import subprocess
import sys

html, cpu_secs, wall_secs = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
text = open(html).read()
match = re.search(r"const UNIT_DATA = (\[.*?\]);\n", text, re.S)
if not match:
    sys.exit(f"{html}: no UNIT_DATA (is it a cargo --timings report?)")
units = json.loads(match.group(1))
meta = json.loads(subprocess.check_output(["cargo", "metadata", "--format-version", "1"], stderr=subprocess.DEVNULL))
packages = {p["id"]: p for p in meta["packages"]}
workspace = set(meta["workspace_members"])
graph = {n["id"]: [d["pkg"] for d in n["deps"]] for n in meta["resolve"]["nodes"]}
STACKS = {
    "zenoh (TCP, Unix sockets, QUIC with TLS)": ["zenoh"],
    "console (eframe, egui, egui_plot, egui_kittest)": ["eframe", "egui", "egui_plot", "egui_kittest"],
    "candle (candle-core, candle-nn; candle-core pulls tokenizers)": ["candle-core", "candle-nn"],
    "LeRobot export (parquet, openh264, mp4)": ["parquet", "openh264", "mp4"],
    "V4L2 capture (v4l; bindgen at build time)": ["v4l"],
    "MCAP (mcap)": ["mcap"],
    "test and bench tools (criterion, proptest)": ["criterion", "proptest"],
    "policy figures (plotters)": ["plotters"],
    "secure profile certificates (rcgen, x509-parser)": ["rcgen", "x509-parser"],
}
SHARED = "shared by several (serde, tokio, syn, regex, rand, ...)"
OWN = "the workspace's own crates (libraries, binaries, tests)"
by_name = collections.defaultdict(list)
for i, p in packages.items():
    by_name[p["name"]].append(i)


def closure(starts, avoid=frozenset()):
    seen, stack = set(), list(starts)
    while stack:
        x = stack.pop()
        if x in seen or x in avoid:
            continue
        seen.add(x)
        stack.extend(graph.get(x, []))
    return seen


roots = {k: {i for n in names for i in by_name[n]} for k, names in STACKS.items()}
direct = closure(workspace, avoid=set().union(*roots.values()))
reach = {k: closure(r) for k, r in roots.items()}
owner = {}
for i in packages:
    hits = [k for k, c in reach.items() if i in c]
    owner[i] = OWN if i in workspace else (hits[0] if len(hits) == 1 and i not in direct else SHARED)
key = {(p["name"], p["version"]): i for i, p in packages.items()}
charged = collections.Counter()
per_crate = collections.Counter()
versions = collections.defaultdict(lambda: collections.Counter())
for u in units:
    charged[owner.get(key.get((u["name"], u["version"])), SHARED)] += u["duration"]
    per_crate[(u["name"], u["version"])] += u["duration"]
    versions[u["name"]][u["version"]] += u["duration"]
total = sum(charged.values())
print(f"Cold test build: **{cpu_secs:.0f} CPU-s** (user + system), {wall_secs / 60:.1f} min wall, {len(units)} compiled units; "
      f"the units' own times add up to {total:.0f} s.\n")
print("| stack | compile s | share |")
print("|---|---:|---:|")
for k, v in charged.most_common():
    print(f"| {k} | {v:.0f} | {100 * v / total:.0f} % |")
print()
print("The slowest crates (all their units):\n")
print("| crate | s |")
print("|---|---:|")
for (name, version), v in per_crate.most_common(15):
    print(f"| {name} {version} | {v:.0f} |")
dups = {n: vs for n, vs in versions.items() if len(vs) > 1}
extra = sum(sum(vs.values()) - max(vs.values()) for vs in dups.values())
worst = sorted(dups.items(), key=lambda kv: -(sum(kv[1].values()) - max(kv[1].values())))[:8]
print(f"\nCrates compiled in more than one version: {len(dups)}, costing {extra:.0f} s beyond one version each; the largest: "
      + ", ".join(f"{n} ({', '.join(sorted(vs))})" for n, vs in worst) + ".\n")
floor = charged[OWN] + charged[SHARED]
named = sum(charged[k] for k in STACKS if k.split(" ")[0] in ("zenoh", "console", "candle"))
print(f"The workspace's own crates and the shared ones alone take {floor:.0f} s; zenoh, the console and candle, "
      f"three dependencies the project is built on, {named:.0f} s more.")
