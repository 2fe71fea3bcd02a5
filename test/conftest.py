"""Shared test set-up: import the package from this source tree; shared fixtures."""

import os
import sys

import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO_ROOT not in sys.path:
    sys.path.insert(0, REPO_ROOT)

from aitsm_control.trials.trial_nodes import domain_ids  # noqa: E402


@pytest.fixture
def domain(monkeypatch):
    """A ROS domain id of this test's own, also set (with localhost discovery) in this
    process, so that its nodes and the subprocesses it starts see only each other.

    The ids come from :func:`aitsm_control.trials.trial_nodes.domain_ids` (1-101, the range
    every RMW accepts); a module-scoped fixture, or a test that needs several, calls it.
    """
    (d,) = domain_ids(1)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(d))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return d
