"""ROS-free simulation: the offline closed loop as one compiled run.

:func:`run_metrics` scores one run without keeping its series; :func:`run_record` records
it as :func:`aitsm_control.trials.offline.run_offline` does, with the same numbers. This
package never imports rclpy.
"""

from .closed_loop import DIVERGENCE_BOUND_RAD, SATURATION_TOLERANCE, run_metrics, run_record

__all__ = ['DIVERGENCE_BOUND_RAD', 'SATURATION_TOLERANCE', 'run_metrics', 'run_record']
