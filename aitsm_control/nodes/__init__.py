"""The package's ROS 2 nodes: ``controller``, ``simulator`` and ``recorder``.

Each node is wiring: it moves messages and parameters in and out of the ROS-free libraries
(:mod:`aitsm_control.core`, :mod:`aitsm_control.plant`, :mod:`aitsm_control.control`).
"""
