"""Shared pytest configuration: a hypothesis profile fit for CI's two cores, and the
Tsai-Tahmasebi set-up of the controller and simulation tests (``from conftest import DT, HOME``
for the constants; ``model`` and ``q_home`` are fixtures)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from screwkin import Pose
from screwkin.manipulators import TsaiTahmasebi

settings.register_profile(
    "screwplan",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.load_profile("screwplan")

#: Control period of the controller and simulation tests, s.
DT = 1e-3
#: Home pose of the Tsai-Tahmasebi robot of those tests (platform 0.17 m up, level).
HOME = Pose(np.array([0.0, 0.0, 0.17]), np.eye(3))


@pytest.fixture(scope="module")
def model():
    """The symmetric Tsai-Tahmasebi robot (platform radius 0.1 m, limbs 0.25 m); a module may
    define its own ``model`` fixture, which then takes precedence."""
    return TsaiTahmasebi.symmetric(platform_radius=0.1, limb_length=0.25)


@pytest.fixture(scope="module")
def q_home(model):
    """Motor positions of :data:`HOME` on ``model``, m."""
    return np.asarray(model.inverse_kinematics(HOME), dtype=float)
