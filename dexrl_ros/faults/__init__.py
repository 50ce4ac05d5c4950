"""Fault campaign of the node graph (issue 7): crashes (kill -9 of a random node at a random
moment, restarted with the same command line), checked against the graph's safety and data
promises. See :mod:`dexrl_ros.faults.campaign` and docs/faults.md."""
