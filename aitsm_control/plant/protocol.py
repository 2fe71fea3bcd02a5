"""The interface every simulated plant implements: what a driver would see of an arm.

A plant is stepped one control period at a time with the motor-side torque command and
reports what a drive reports: the measured joint positions and rates, and the torque it
applied during the period (its clamp and actuation delay included). The simulator node,
the trials and the tuning loop use only this interface, so that the paper's 2-joint
flexible-joint arm (:class:`~aitsm_control.plant.FlexibleJointArm`) and an arm given as a
model file run through the same code. Only the plants themselves know a joint count.

This module never imports rclpy.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ['Plant']


@runtime_checkable
class Plant(Protocol):
    """A simulated arm with ``n_joints`` actuated joints, stepped at its control period.

    Attributes
    ----------
    joint_names : tuple of str, length n
        Names of the actuated joints, in the order of every array below.
    n_joints : int
        Number of actuated joints n.
    dt : float [s]
        Control period: one :meth:`step` advances the plant by ``dt``.
    effort_limit : (n,) ndarray [N m]
        Clamp of the applied torque per joint.
    t : float [s]
        Simulated time since the last :meth:`reset`.
    tick : int
        Control periods stepped since the last :meth:`reset`.
    """

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    @property
    def n_joints(self) -> int: ...

    @property
    def dt(self) -> float: ...

    @property
    def effort_limit(self) -> np.ndarray: ...

    @property
    def t(self) -> float: ...

    @property
    def tick(self) -> int: ...

    def reset(self, q0=None) -> None:
        """Put the arm at rest at ``q0`` (n,) [rad] (default: its initial positions), held
        by its gravity torque, with time, delay line and noise generators restarted."""

    def step(self, tau) -> None:
        """Advance one control period with the motor-side command ``tau`` (n,) [N m], held
        over the period, clamped to ``effort_limit`` and delayed as the drive delays it.

        Raises ``ValueError`` for a wrong shape or a value that is not finite."""

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return copies of ``(q [rad], dq [rad/s], effort [N m])``, each (n,), as the
        driver reports them: encoder quantization and noise on q, the applied torque."""

    def gravity_torque(self, q=None) -> np.ndarray:
        """Static joint torque that holds the arm at ``q`` (n,) [rad] (default: the current
        true position), (n,) [N m]; the simulator's hold until the first command."""
