"""MCAP recording and replay in the rosbag2 layout.

schema, qos, writer, reader and recover work without rclpy; recorder and player are the nodes.
"""
