"""harness.closedloop: complete games between policies (Methods 4.4): matches, the round-robin
tournament, the simulated human-AI evaluation, and the RL environments (docs/closedloop.md).

Modules import their heavy dependencies themselves; this package imports nothing.
"""
