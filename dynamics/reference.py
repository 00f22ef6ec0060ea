"""Reference poses and configurations of the thesis case (Li 2014, section 3.3.2), SI units.

POINT_A_P, POINT_A_R: the tool pose at point A = [1.5 m, 1.0 m, 0 m, 150 deg, 0 deg, -150 deg]
(roll-pitch-yaw about the fixed axes). Q_A: serial joints [l1 m, l2 m, a3 rad, a4 rad] near the
built-in IWR model's stiffest configuration at point A (min-eig index; found by DE + NLP; the
thesis's own optimum is l1 = 1.868 m, l2 = 0.362 m, a3 = 30.02 deg, a4 = -74.93 deg). Used by the
examples, the benchmarks and the tests as a well-conditioned, reachable configuration.
"""
from __future__ import annotations

import numpy as np

from dynamics.spatial import rpy_to_matrix

POINT_A_P = np.array([1.5, 1.0, 0.0])
POINT_A_RPY = np.radians([150.0, 0.0, -150.0])
POINT_A_R = rpy_to_matrix(POINT_A_RPY)
Q_A = np.array([1.74933, 0.35600, np.radians(28.8187), np.radians(-77.1055)])
