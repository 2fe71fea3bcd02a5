"""ROS 2 helpers shared by the nodes: QoS profiles, spinning, parameters, lockstep time.

Everything here imports rclpy; the ROS-free libraries never import this package.
"""
