"""The TCU as a bus node: `node` (the tick state machine over python-can and
`can_bridge`) and `session` (a trial source for the learning loop, with a local
ECU when both nodes share a process)."""
