"""harness.closedloop: complete games between policies (Methods 4.4): matches, the round-robin
tournament, the simulated human-AI evaluation, and RL environments (docs/closedloop.md)."""
