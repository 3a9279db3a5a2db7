# The collector's state, published on change and at 10 Hz.
uint8 IDLE=0
uint8 RECORDING=1
# Between episodes: the last episode can still be labelled or discarded.
uint8 RESETTING=2
std_msgs/Header header
string dataset
uint8 phase
# Episode being recorded, or the last one finished (-1: none yet).
int64 episode_index
string task
# "", "success" or "failure".
string label
float64 episode_duration_s
# Reset phase: seconds left (0 outside the reset phase).
float64 reset_remaining_s
# Finished episodes in the dataset.
uint64 episodes_in_dataset
uint64 last_request_id
bool last_request_accepted
string last_request_reason
openarm_msgs/StreamStats[] streams
# Crash safety of the episode being recorded (schema version 7; all 0 when
# not recording). Ages, seconds, of the oldest received message that a
# kill -9 of the collector would lose now (not yet handed to the OS), and
# the worst of this episode:
float64 unsaved_s
float64 max_unsaved_s
# The same for a power cut (not yet fsynced); -1 with fsync off:
float64 unsynced_s
float64 max_unsynced_s
# The collector's promise for unsaved_s (chunk duration + close slack); a
# max_unsaved_s above it means the machine starved the writer.
float64 loss_bound_s
