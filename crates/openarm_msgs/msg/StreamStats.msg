# What the collector received on one topic during the current episode.
string topic
uint64 messages
# Sequence gaps seen (each gap is one or more missing messages).
uint64 gaps
# Messages missing according to the stream's sequence numbers.
uint64 missing
# Effective rate over the episode, Hz.
float64 rate_hz
# Longest time between two consecutive messages, s.
float64 largest_interval_s
