# Drive the collector (console, foot pedal, script, `collector start`).
# The answer comes in CollectorState (last_request_id, accepted, reason).
# Start an episode; `task` is the instruction, `operator` who demonstrates.
uint8 START=0
# Finish the episode in progress; the file becomes episode_NNNNNN.mcap.
uint8 STOP=1
# Drop the episode in progress (or the last finished one during the reset
# phase): its file moves to discarded/, nothing is deleted.
uint8 DISCARD=2
# Label the episode in progress (or the last finished one) a success.
uint8 MARK_SUCCESS=3
# Label it a failure.
uint8 MARK_FAILURE=4
# End the reset phase now (the scene is ready for the next episode).
uint8 RESET_DONE=5
std_msgs/Header header
# Chosen by the requester; echoed in CollectorState.last_request_id.
uint64 request_id
uint8 command
string task
string operator
# Who asks (console, cli, pedal, ...).
string requester
