"""A ROS-free ControlLoop driven tick by tick on a clock of the test's own.

Shared by ``test_control_loop.py`` and ``test_faults.py``. The loop is the one the
controller node runs (``aitsm_control.control.control_loop``), built from the shipped
params file, with the safety parameters' defaults; the rig plays the driver (a JointState
every millisecond at a fixed pose) and the node (the clocks, and collecting each tick's
command and state row). Log lines go to Python's ``logging`` (``caplog`` sees them).
"""

from pathlib import Path

import numpy as np

from aitsm_control.control import safety, state_layout
from aitsm_control.control.control_loop import ControlLoop
from aitsm_control.control.reference_sources import SinusoidSource
from aitsm_control.core import CONTROLLER_CLASSES, SinusoidReference, load_params_file, make_gains

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
JOINTS = ['joint1', 'joint2']
DT = 0.001
ARM_Q = (0.1, -0.1)
ARM_EFFORT = (10.0, 2.0)   # what the rig's driver reports as applied: a holding torque
T0_NS = 1_000_000_000      # the driver's first stamp minus one period


def params(kind='aitsm'):
    """The shipped params file of ``kind`` as a mapping."""
    return load_params_file(CONFIG / f'{kind}.yaml')


def sinusoid(values):
    """The built-in reference of a parameter mapping."""
    return SinusoidSource(SinusoidReference(values['reference_amplitude'],
                                            values['reference_period'],
                                            values['reference_offset']))


class LoopRig:
    """A ControlLoop, its driver and its clocks.

    Parameters
    ----------
    kind : {'aitsm', 'itsm'}
    law_class : type, optional
        The law's class (default the kind's); a subclass may misbehave on purpose.
    stamp_time : bool, optional
        As ``ControlLoop`` (``trigger: state``).
    sample_checks, plausibility, tde_torque : optional
        As ``ControlLoop``.
    **overrides
        Parameter values over the params file and the safety defaults.

    Attributes
    ----------
    now : float [s]
        The clock of the watchdog and, in integer nanoseconds, of the loop.
    cmds, states, faults : list
        Per tick that commanded: a copy of the command, the decoded state row, the fault.
    """

    def __init__(self, kind='aitsm', law_class=None, stamp_time=False, sample_checks=(),
                 plausibility=None, tde_torque='commanded', **overrides):
        self.values = params(kind)
        self.safety = {p.name: p.default_value(len(JOINTS)) for p in safety.SAFETY_PARAMS}
        for name, value in overrides.items():
            (self.safety if name in safety.SAFETY_PARAM_NAMES else self.values)[name] = value
        law = (law_class or CONTROLLER_CLASSES[kind])(make_gains(kind, self.values, DT))
        self.loop = ControlLoop(law, sinusoid(self.values),
                                safety.check_safety_values(self.safety, len(JOINTS), DT),
                                stamp_time=stamp_time, sample_checks=sample_checks,
                                plausibility=plausibility, tde_torque=tde_torque)
        self.now = 0.0
        self.stamp_ns = T0_NS
        self.q = np.array(ARM_Q)
        self.dq = np.zeros(2)
        self.effort = np.array(ARM_EFFORT)
        self.cmds, self.states, self.faults = [], [], []

    @property
    def now_ns(self):
        return round(self.now * 1e9)

    def feed(self, stamp_ns=None, q=None):
        """One JointState (the next stamp unless given); returns whether it was accepted."""
        if stamp_ns is None:
            self.stamp_ns += 1_000_000
            stamp_ns = self.stamp_ns
        position = [float(v) for v in (self.q if q is None else q)]
        return self.loop.receive(list(JOINTS), position, [float(v) for v in self.dq],
                                 [float(v) for v in self.effort], stamp_ns, self.now)

    def record(self, out):
        if out is not None:
            command, state, fault = out
            self.cmds.append(command.copy())
            self.states.append(state_layout.decode_state(state.ravel(), self.dims))
            self.faults.append(fault)
        return out

    @property
    def dims(self):
        return [label for label, _, _ in state_layout.layout_dims(JOINTS)]

    def tick(self, period=DT):
        """One tick at ``now``; returns what the loop returned."""
        return self.record(self.loop.tick(self.now_ns, self.now, period))

    def run(self, ticks, feed=True):
        """``ticks`` ticks of 1 ms, each half a period after a new JointState if ``feed``."""
        for _ in range(ticks):
            self.now += DT
            if feed:
                self.feed()
            t, self.now = self.now, self.now + DT / 2
            self.tick()
            self.now = t

    def set(self, **values):
        """Stage new safety values, as the node's parameter callback does once they pass
        ``check_safety_values`` (which raises, naming the rule, if they do not)."""
        proposed = {**self.safety, **values}
        checked = safety.check_safety_values(proposed, len(JOINTS), DT)
        self.safety = proposed
        self.loop.stage(safety_values=checked)
