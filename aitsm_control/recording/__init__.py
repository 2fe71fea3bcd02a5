"""ROS-free conventions of the package's rosbag2 recordings, and reading them back.

The ``recorder`` node writes what :mod:`.bag_io` reads; both share the names defined there.
"""
