"""ROS-free parts of the controller's loop.

The controller node is wiring over these: the joint-state checks (:mod:`.joint_state_check`),
the watchdog, stamp order and output limits (:mod:`.safety`), loop-timing statistics
(:mod:`.timing`) and the layout of the ``~/state`` topic (:mod:`.state_layout`). Nothing here
imports rclpy; each module takes values and returns values.
"""
