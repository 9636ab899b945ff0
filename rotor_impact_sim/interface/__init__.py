"""The twin's ROS interface in one place: names, types and QoS, messages, parameter specs.

topics (topic and node names, types, QoS), codec (the messages as CDR bytes, ROS-free),
raw_messages, ros_conversions, the parameter specs and their checks. May import: core/, rclpy
and the message packages. Must not import: any other folder.
"""
