#!/usr/bin/env python3
"""The same-run baseline of the wrench QP benchmark: the two-feet problem of
`cargo bench -p controllers --bench wrench_qp` (12 variables, 6 equalities, 22 inequalities,
the same patches, weights, poses and sequence of demands), solved by OSQP (PyPI `osqp`)
through its data update and warm start. Prints the median µs per call of `update + solve`
and of `solve` alone; both include Python's call overhead (about 1-2 µs per call into the
C library, plus the numpy work of building the matrix values, which the first figure holds).
OSQP runs at eps 1e-6 (its default 1e-3 would be far looser than clarabel's 1e-8).
    python3 controllers/benches/wrench_qp_osqp.py"""
import json
import time

import numpy as np
import osqp
import scipy.sparse as sp

MU, TORSION, MG = 0.6, 0.01, 33.0 * 9.81
WEIGHTS = np.array([1.0, 1.0, 1.0, 100.0, 100.0, 100.0] * 2)
# (lower x, upper x), (lower y, upper y) of each patch, as in the Rust benchmark.
PATCHES = [((0.0535, 0.1065), (0.031, 0.041)), ((0.0535, 0.1065), (0.041, 0.031))]
FEET = [np.array([0.0, 0.07, 0.0]), np.array([0.0, -0.07, 0.0])]


def rows(patch):
    (xl, xu), (yl, yu) = patch
    return np.array([
        [1, 1, -MU, 0, 0, 0], [1, -1, -MU, 0, 0, 0], [-1, 1, -MU, 0, 0, 0], [-1, -1, -MU, 0, 0, 0],
        [0, 0, -TORSION, 0, 0, 1], [0, 0, -TORSION, 0, 0, -1],
        [0, 0, -xu, 0, -1, 0], [0, 0, -xl, 0, 1, 0], [0, 0, -yu, 1, 0, 0], [0, 0, -yl, -1, 0, 0],
        [0, 0, -1, 0, 0, 0]], dtype=float)


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def x_matrix(com):
    x = np.zeros((6, 12))
    for k, p in enumerate(FEET):
        x[:3, 6 * k:6 * k + 3] = np.eye(3)
        x[3:, 6 * k + 3:6 * k + 6] = np.eye(3)
        x[3:, 6 * k:6 * k + 3] = skew(p - com)
    return x


G = np.zeros((22, 12))
G[:11, :6] = rows(PATCHES[0])
G[11:, 6:] = rows(PATCHES[1])


def demand(k):
    y = 0.03 * ((k % 100) / 50.0 - 1.0)
    return np.array([0.0, y, 0.5]), np.array([0.0, 2.0 * y, MG, 5.0 * y, 1.0, 0.0])


# The equality block's pattern is dense (its values change, zeros included), so that OSQP's
# value updates keep the pattern; the entries are listed in column-major (CSC) order.
com, rate = demand(0)
a_dense = np.vstack([x_matrix(com), G])
mask = np.vstack([np.ones((6, 12)), G != 0])
ri, ci = np.nonzero(mask.T)
order = np.lexsort((ci, ri))
cols, rws = ri[order], ci[order]
a = sp.csc_matrix((a_dense[rws, cols], (rws, cols)), shape=(28, 12))
lower = np.concatenate([rate, -np.inf * np.ones(22)])
upper = np.concatenate([rate, np.zeros(22)])
prob = osqp.OSQP()
prob.setup(sp.diags(WEIGHTS).tocsc(), np.zeros(12), a, lower, upper, verbose=False, eps_abs=1e-6, eps_rel=1e-6,
           warm_starting=True, polishing=False)
prob.solve()

full, solve_only = [], []
k = 0
for rnd in range(21):
    t_full, t_solve, n = 0.0, 0.0, 2000
    for _ in range(n):
        k += 1
        t0 = time.perf_counter()
        com, rate = demand(k)
        ax = np.vstack([x_matrix(com), G])[rws, cols]
        lower[:6] = rate
        upper[:6] = rate
        prob.update(Ax=ax, l=lower, u=upper)
        t1 = time.perf_counter()
        res = prob.solve()
        t2 = time.perf_counter()
        assert res.info.status == "solved", res.info.status
        t_full += t2 - t0
        t_solve += t2 - t1
    full.append(t_full * 1e6 / n)
    solve_only.append(t_solve * 1e6 / n)
print(json.dumps({"osqp_update_and_solve_us": float(np.median(full)), "osqp_solve_us": float(np.median(solve_only)),
                  "osqp_version": osqp.__version__}))
