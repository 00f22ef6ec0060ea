import numpy as np
import pytest

from dynamics.description import load_robot
from dynamics.spatial import rpy_to_matrix

POINT_A_P = np.array([1.5, 1.0, 0.0])
POINT_A_R = rpy_to_matrix(np.radians([150.0, 0.0, -150.0]))
# The model's stiffest configuration at point A (found by DE + NLP, checked in test_planner).
Q_A = np.array([1.74933, 0.35600, np.radians(28.8187), np.radians(-77.1055)])


@pytest.fixture(scope="session")
def robot():
    return load_robot("iwr")


@pytest.fixture(scope="session")
def stiffness_model(robot):
    from stiffness.model import StiffnessModel
    return StiffnessModel(robot)


@pytest.fixture(scope="session")
def kin(robot):
    from dynamics.hybrid import HybridKinematics
    return HybridKinematics(robot)
