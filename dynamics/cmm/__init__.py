"""Seed 000's water-hydraulic CMM/SCEE (the ITER cassette manipulator) as the built-in robot ``cmm``.

Not an IWR-like hybrid: two closed-chain 2-DOF systems (lift-tilt and CRO-HRO), each joint
driven by a valve-controlled water-hydraulic cylinder, controlled joint by joint.

- :mod:`dynamics.cmm.description`: the TOML (dynamics/robots/cmm.toml) as frozen models;
- :mod:`dynamics.cmm.kinematics`: Table 1's DH chain (Eq. 1-2), the joint-to-actuator maps and
  their Jacobians (Eq. 4-6, 20-25);
- :mod:`dynamics.cmm.mechanics`: inertia and gravity (Eq. 7-9, 26-32), static cylinder forces
  (Figs 3-4), oil-column stiffness and the vibration modes (Eq. 10-12), the velocity gains;
- :mod:`dynamics.cmm.gains`: the gain rules (Eq. 13, the rule of thumb, Eq. 14, Eq. 19);
- :mod:`dynamics.cmm.control`: the joint controllers (phase-lag P, acceleration feedback, the
  kinematic decoupling of Eq. 15-18) on the controller interface of dynamics.control.base;
- :mod:`dynamics.cmm.simulate`: the closed-loop simulation of one 2-DOF system and the seed's
  experiments (steps, coupled tracking).
"""
