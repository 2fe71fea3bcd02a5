"""``tune``: a multi-objective search of a law's gains on the simulated arm.

:mod:`.space` builds the search space from the spec table, :mod:`.evaluation` scores a gain
set over a scenario set (tracking and smoothness), :mod:`.study` runs optuna studies on a
shared storage, :mod:`.outputs` writes the tuned params files, the report and the figures,
and :mod:`.cli` is the console script. Nothing here imports rclpy.
"""
