"""ROS-free parts of the controller's loop.

The controller node is wiring over :class:`.control_loop.ControlLoop` (:mod:`.control_loop`:
a measurement in, a command and a state row out), which is built from the others: the
joint-state checks (:mod:`.joint_state_check`), the watchdog, stamp order and output limits
(:mod:`.safety`), loop-timing statistics (:mod:`.timing`), the reference sources
(:mod:`.reference_sources`), the layout of the ``~/state`` topic (:mod:`.state_layout`) and
throttled log lines (:mod:`.throttle`). :mod:`.realtime` holds the real-time settings of the
thread that spins a node (SCHED_FIFO, locked memory, CPU affinity), which both nodes'
``main()`` apply. Nothing here imports rclpy; each module takes values and returns values.
"""
