"""The ROS 2 nodes, each one small class over a ROS-free core, and the life of a node process.

simulator, controller, recorder, replay, foxglove_relay; node_main and ros_start start, run
and stop them. May import: rclpy and core/, interface/, control/, bag/, live/, shadow/.
Must not import: studies/, bench/, tools/.
"""
