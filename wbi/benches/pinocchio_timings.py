#!/usr/bin/env python3
"""Pinocchio (PyPI `pin`) per-call medians on the same 23-DoF floating-base iCub, for the
same-run baseline of docs/benchmarks.md. Python adds about 0.5 µs per call (shared/design).
Prints one JSON object name -> µs.   python3 wbi/benches/pinocchio_timings.py"""
import json
import os
import sys
import time

import numpy as np
import pinocchio as pin

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pinocchio_model import reduced_model  # noqa: E402  (the model of pinocchio_model.py)

m = reduced_model()
d = m.createData()
q = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq)) if False else pin.neutral(m)
q[7:] = np.linspace(-1, 1, m.nq - 7)
v = np.linspace(-0.5, 0.5, m.nv)
a = np.linspace(0, 0.3, m.nv)
tau = pin.rnea(m, d, q, v, a)
fid = m.getFrameId("l_sole")


def med(f, n=20000):
    for _ in range(2000):
        f()
    batches = []
    for _ in range(21):
        t = time.perf_counter()
        for _ in range(n // 20):
            f()
        batches.append((time.perf_counter() - t) * 1e6 / (n // 20))
    return sorted(batches)[len(batches) // 2]


def fk_all():
    pin.forwardKinematics(m, d, q)
    pin.updateFramePlacements(m, d)


def jac():
    pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL_WORLD_ALIGNED)


def com_j():
    pin.centerOfMass(m, d, q)
    pin.jacobianCenterOfMass(m, d, q)


pin.forwardKinematics(m, d, q)
out = {
    "rnea": med(lambda: pin.rnea(m, d, q, v, a)),
    "crba": med(lambda: pin.crba(m, d, q)),
    "fk_all": med(fk_all),
    "jacobian": med(jac),
    "com_jacobian": med(com_j),
    "cmm": med(lambda: pin.computeCentroidalMap(m, d, q)),
    "aba": med(lambda: pin.aba(m, d, q, v, tau)),
}
print(json.dumps(out))
