# Foxglove's type: several transforms at once (its 3D panel builds the
# frame tree from them).
foxglove_msgs/FrameTransform[] transforms
