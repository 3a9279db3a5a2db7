#!/usr/bin/env python3
"""Decode every openarm_msgs sample with an independent ROS 2 CDR decoder
(Python mcap-ros2-support, built from the published ros2msg schema) and
compare each field with the value the Rust side encoded.

    cargo run -q -p openarm_msgs --example dump_samples | python3 check_with_mcap_ros2.py
"""
import json
import math
import sys

from mcap_ros2._dynamic import generate_dynamic


def same(got, want, path):
    if isinstance(want, dict):
        for key, value in want.items():
            same(getattr(got, key), value, f"{path}.{key}")
    elif isinstance(want, list):
        got = list(got)
        if len(got) != len(want):
            raise AssertionError(f"{path}: {len(got)} elements, want {len(want)}")
        for i, (g, w) in enumerate(zip(got, want)):
            same(g, w, f"{path}[{i}]")
    elif isinstance(want, bool):
        if bool(got) != want:
            raise AssertionError(f"{path}: {got!r} != {want!r}")
    elif isinstance(want, float):
        if not math.isclose(got, want, rel_tol=0, abs_tol=0) and got != want:
            raise AssertionError(f"{path}: {got!r} != {want!r}")
    elif got != want:
        raise AssertionError(f"{path}: {got!r} != {want!r}")


passed = failed = 0
for line in sys.stdin:
    sample = json.loads(line)
    name = sample["type"]
    try:
        decoders = generate_dynamic(name.replace("/msg/", "/"), sample["schema"])
        decoder = decoders[name.replace("/msg/", "/")]
        decoded = decoder(bytes.fromhex(sample["cdr_hex"]))
        same(decoded, sample["value"], name)
        passed += 1
        print(f"ok   {name}")
    except Exception as e:  # noqa: BLE001 - report every failure, keep going
        failed += 1
        print(f"FAIL {name}: {type(e).__name__}: {e}")
print(f"{passed} passed, {failed} failed")
sys.exit(1 if failed or passed == 0 else 0)
