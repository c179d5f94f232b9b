"""Shared test helpers: real data from ../shared/data, and an isolated ROS 2 environment per test run."""
import os
import random

import pytest

from ptt_ros.paths import shared_data_dir

REQUIRE_SHARED_DATA = os.environ.get('PTT_REQUIRE_SHARED_DATA') == '1'

# DDS stays on this machine and away from other test runs.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(10, 200)))
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


def shared_data(name):
    """Path of ../shared/data/<name>; skips when absent, fails instead in CI (PTT_REQUIRE_SHARED_DATA=1)."""
    path = shared_data_dir() / name
    if not path.exists():
        message = f'shared data {path} is absent'
        if REQUIRE_SHARED_DATA:
            pytest.fail(message + ' (PTT_REQUIRE_SHARED_DATA=1)')
        pytest.skip(message)
    return path


@pytest.fixture
def ros_domain_env():
    """Environment for a ROS subprocess: loopback discovery and a domain id unique to this test."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(10, 200))
    return env
