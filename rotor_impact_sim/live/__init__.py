"""The twin live without ROS: the Foxglove server and its channels, the layout, the 3D scene.

The foxglove_relay node (nodes/foxglove_relay.py) feeds the relay from its subscriptions.
May import: core/, interface/ (names and the ROS-free codec), bag/. Must not import: rclpy,
nodes/, studies/, bench/, tools/.
"""
