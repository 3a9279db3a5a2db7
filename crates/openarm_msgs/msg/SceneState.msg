# Poses of the objects and goals of a scene (a simulated task, or a pose
# tracker), in the world (observation) frame. Entry i is name[i], its
# position position_m[3i..3i+3] and orientation orientation_xyzw[4i..4i+4].
std_msgs/Header header
# +1 per message of this source.
uint64 seq
# Task instruction.
string task
string[] name
# x y z per entry, m.
float64[] position_m
# Unit quaternion x y z w per entry.
float64[] orientation_xyzw
# The arm holding each entry, "" if none.
string[] held_by
