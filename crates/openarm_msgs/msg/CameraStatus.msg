# One camera's health, about once a second, from the camera process.
# header.stamp: when the counts were taken; header.frame_id: the camera.
std_msgs/Header header
# +1 per message of this camera.
uint64 seq
# The camera's name (the key level under camera/).
string camera
# Where its frames come from: a V4L2 device path, or "sim".
string source
uint32 width
uint32 height
# Frame rate asked for, Hz.
float64 rate_hz
# Frames the source delivered since the process started.
uint64 frames_captured
# Frames lost before publishing: the driver's sequence gaps, or, for a
# simulated camera, frame times the renderer was too late for.
uint64 frames_dropped
# Frames published (each one CompressedImage).
uint64 frames_published
# Sequence number of the last published frame (the driver's, or the
# simulated camera's frame index).
uint64 last_frame_seq
# UNIX time minus the capture clock (CLOCK_MONOTONIC for V4L2), ns, as last
# measured: capture stamps are mapped to the UNIX clock with it. 0 when
# the source stamps on the UNIX clock itself.
int64 clock_offset_ns
# Time to encode the last frame, s (0 for frames passed through).
float64 encode_secs
