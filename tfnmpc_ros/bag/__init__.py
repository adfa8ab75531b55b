"""MCAP recording and replay in the rosbag2 layout, reports and the replay check.

schema, qos, writer, reader and recover work without rclpy; recorder and player are nodes.
May import: nodes, plots, core.
"""
