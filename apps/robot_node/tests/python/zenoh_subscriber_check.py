#!/usr/bin/env python3
"""A subscriber nobody here wrote: Python eclipse-zenoh receives the robot
node's arm states, fetches the published ros2msg schema from the node's
schema queryable, and decodes the CDR bytes with mcap-ros2-support.

    zenoh_subscriber_check.py ENDPOINT ROBOT
"""
import json
import sys
import time

import zenoh
from mcap_ros2._dynamic import generate_dynamic

endpoint, robot = sys.argv[1], sys.argv[2]
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(conf)

checks = []


def check(name, ok, detail=""):
    checks.append(ok)
    print(("ok   " if ok else "FAIL ") + name + (f": {detail}" if detail else ""))


# The schema, from the node.
schema = None
deadline = time.time() + 30
while schema is None and time.time() < deadline:
    for reply in session.get(f"openarm/{robot}/schema/openarm_msgs/msg/ArmState", timeout=3.0):
        if reply.ok is not None:
            schema = reply.ok.payload.to_bytes().decode()
    if schema is None:
        time.sleep(0.2)
check("schema served", schema is not None and schema.startswith("# State of one arm"))

decoder = generate_dynamic("openarm_msgs/ArmState", schema or "")["openarm_msgs/ArmState"]
sub = session.declare_subscriber(f"openarm/{robot}/arm/*/state")
seen = {}
deadline = time.time() + 30
while len(seen) < 4 and time.time() < deadline:
    sample = sub.try_recv()
    if sample is None:
        time.sleep(0.005)
        continue
    msg = decoder(sample.payload.to_bytes())
    seen.setdefault(msg.header.frame_id, (str(sample.key_expr), msg))

check("all four arms", sorted(seen) == ["left_follower", "left_leader", "right_follower", "right_leader"], sorted(seen))
for arm, (key, msg) in sorted(seen.items()):
    check(f"{arm} key", key == f"openarm/{robot}/arm/{arm}/state", key)
    check(f"{arm} joints", list(msg.name) == ["j1", "j2", "j3", "j4", "j5", "j6", "j7", "gripper"], list(msg.name))
    check(f"{arm} arrays", len(msg.position) == len(msg.velocity) == len(msg.effort) == len(msg.status) == 8)
    check(f"{arm} enabled", all(s == 1 for s in msg.status), list(msg.status))
    check(f"{arm} stamp", abs(msg.header.stamp.sec - time.time()) < 60, msg.header.stamp.sec)
session.close()
passed = sum(checks)
print(f"{passed} passed, {len(checks) - passed} failed")
sys.exit(0 if passed == len(checks) and checks else 1)
