# Foxglove's type: the pose of child_frame_id in parent_frame_id.
builtin_interfaces/Time timestamp
string parent_frame_id
string child_frame_id
geometry_msgs/Vector3 translation
geometry_msgs/Quaternion rotation
