"""harness.closedloop: complete games between policies (Methods 4.4) and the RL environments.

Modules import their heavy dependencies themselves; this package imports nothing.
"""
