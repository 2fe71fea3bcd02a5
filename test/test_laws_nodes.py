"""``controller_type: pid`` and ``tdc`` hold the simulated arm and follow a trajectory.

The rig of ``test_trajectory_node.py``: the simulator and the controller as two processes in
lockstep simulation time, with the shipped ``config/pid.yaml`` / ``config/tdc.yaml``
(``reference: hold``), in a ROS domain and namespace of their own; a probe sends a
three-point quintic trajectory and reads ``controller/state``.
"""

import random

import numpy as np
import pytest
from test_trajectory_node import CONFIG, START_TIMEOUT, WAIT_S, Probe, start_nodes

from aitsm_control.trials.trial_nodes import RunProcesses, domain_ids

pytestmark = pytest.mark.slow

#: Largest drift of a held joint over 2 s [deg]: two encoder counts and a little more, as
#: neither law has a model of the arm's friction.
HOLD_TOLERANCE_DEG = 0.1
#: Final |q - q_end| half a second after the trajectory's end [deg].
FINAL_TOLERANCE_DEG = 0.3


@pytest.fixture(scope='module', params=['pid', 'tdc'])
def arm(request, tmp_path_factory):
    kind = request.param
    tmp = tmp_path_factory.mktemp(f'law_{kind}')
    domain = domain_ids(1)[0]
    namespace = f'/{kind}{random.SystemRandom().getrandbits(40):010x}'
    probe = Probe(domain, namespace)
    procs = RunProcesses(namespace, domain, tmp)
    start_nodes(procs, namespace, CONFIG / 'simulator.yaml', CONFIG / f'{kind}.yaml',
                lockstep=True)
    try:
        probe.wait(lambda: probe.t() >= 0.0 and probe.node.count_subscribers(
            'controller/joint_trajectory') > 0, START_TIMEOUT, 'the controller')
        yield {'kind': kind, 'probe': probe}
    finally:
        codes = (procs.stop('controller', 15.0), procs.stop('simulator', 15.0))
        probe.close()
    assert codes == (0, 0), (tmp / 'controller.log').read_text(errors='replace')


def test_holds_its_start_pose(arm):
    probe = arm['probe']
    probe.wait(lambda: probe.t() >= 2.0, WAIT_S, '2 s of holding')
    q, qd = probe.rows(0.0, 'q'), probe.rows(0.0, 'qd')
    # The reference is the first measured position, at rest, the whole time.
    np.testing.assert_array_equal(qd, np.broadcast_to(qd[0], qd.shape))
    drift = np.degrees(np.abs(q - qd[0]).max(axis=0))
    print(f'{arm["kind"]} holding: max |q - q0| over 2 s = {drift.round(4)} deg')
    assert np.all(drift <= HOLD_TOLERANCE_DEG), drift


def test_follows_a_three_point_quintic_trajectory(arm):
    probe = arm['probe']
    t_sent = probe.t()
    targets = np.radians([[10.0, -5.0], [20.0, 5.0], [5.0, 0.0]])
    probe.send([1.0, 2.0, 3.5], targets, velocities=[[0.1, 0.05], [0.0, -0.05], [0, 0]],
               accelerations=np.zeros((3, 2)))
    end = targets[-1]

    def at_end():
        # Times of the rows since the trajectory was sent whose reference is its end point.
        return [s['t'][0] for s in probe.states[:] if s['t'][0] >= t_sent
                and np.all(s['qd'] == end)]

    # The end point held for a second (the trajectory starts when the controller takes it).
    probe.wait(lambda: len(at_end()) > 0 and at_end()[-1] - at_end()[0] >= 1.0,
               WAIT_S + 150.0, 'the trajectory')
    t_end = at_end()[0]
    e = probe.rows(t_sent, 'e')
    q = np.array([s['q'] for s in probe.states[:]
                  if t_end + 0.5 <= s['t'][0] <= t_end + 1.0])
    assert len(q) > 100
    final = np.degrees(np.abs(q - targets[-1]).max(axis=0))
    worst = np.degrees(np.abs(e).max(axis=0))
    print(f'{arm["kind"]} three-point quintic: max |e| = {worst.round(3)} deg, final '
          f'|q - q_end| {final.round(3)} deg')
    assert np.all(final < FINAL_TOLERANCE_DEG), final
    # The motion was followed, not only its end reached: 20 deg moves in a second or two.
    assert np.all(worst < 5.0), worst
    # It took the trajectory's 3.5 s, from about when it was sent.
    assert t_end - t_sent < 3.5 + 1.0, (t_sent, t_end)
