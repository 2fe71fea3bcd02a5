"""Shared test set-up: import the package from this source tree; shared fixtures."""

import os
import random
import sys

import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO_ROOT not in sys.path:
    sys.path.insert(0, REPO_ROOT)


@pytest.fixture
def domain(monkeypatch):
    """A random ROS_DOMAIN_ID for this test, also set in this process.

    test_conformance.py has its own ``domain`` (a plain random id) and overrides this one.
    """
    d = random.randint(1, 200)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(d))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return d
