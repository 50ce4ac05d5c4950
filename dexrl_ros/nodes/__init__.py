"""One thin rclpy node per module: messages <-> arrays, parameters, QoS, timers.

The learning and the simulation live in dexrl_ros.learning and dexrl_ros.sim; a node only
translates between ROS and those functions.
"""
