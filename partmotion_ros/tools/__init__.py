"""The tools beside the node, not part of it: the bag recorder, player and replay, the benchmarks,
the demo and the test harness that starts the installed node."""
