#!/usr/bin/env python3
"""Reference values from Pinocchio for wbi's tests, converted to the MIXED representation.

stdin: {"urdf": path, "joints": [names], "frames": [names], "fixed_base": bool,
        "states": [{"base_pos": [3], "base_quat_wxyz": [4], "s": [n], "nu": [6+n], "nu_dot": [6+n], "tau": [6+n]}]}
stdout: {"total_mass": m, "results": [{"M": [[...]], "h": [...], "g": [...], "tau": [...], "com": [3],
         "Jcom": [[...]], "cmm": [[...]], "frames": {name: {"pos": [3], "rot": [[3x3]], "J": [[6 x nv]], "jdotnu": [6]}}}]}
Pinocchio's free-flyer velocity is body-fixed; MIXED = S·(that) with S = blkdiag(R^T, R^T, I).
"""
import json
import sys

import numpy as np
import pinocchio as pin


def main():
    req = json.load(sys.stdin)
    fixed = req.get("fixed_base", False)
    full = pin.buildModelFromUrdf(req["urdf"]) if fixed else pin.buildModelFromUrdf(req["urdf"], pin.JointModelFreeFlyer())
    keep = set(req["joints"])
    # 1-DoF joints not kept are locked at zero (unbounded revolute joints have nq = 2)
    lock = [jid for jid in range(1, full.njoints) if full.names[jid] not in keep and full.joints[jid].nv == 1]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    data = model.createData()
    nb = 0 if fixed else 6
    # our joint k -> pinocchio q / v index
    qi = [model.joints[model.getJointId(n)].idx_q for n in req["joints"]]
    unbounded = [model.joints[model.getJointId(n)].nq == 2 for n in req["joints"]]
    vi = [model.joints[model.getJointId(n)].idx_v for n in req["joints"]]
    n = len(req["joints"])
    nv = nb + n
    # P maps our velocity ordering to pinocchio's: v_pin = P @ v_ours (for the joint part)
    P = np.zeros((model.nv, nv))
    for k in range(nb):
        P[k, k] = 1.0
    for k in range(n):
        P[vi[k], nb + k] = 1.0
    out = {"total_mass": float(sum(i.mass for i in model.inertias)), "results": []}
    for st in req["states"]:
        w, x, y, z = st["base_quat_wxyz"]
        quat = pin.Quaternion(w, x, y, z)
        quat.normalize()
        R = quat.toRotationMatrix()
        q = pin.neutral(model)
        if not fixed:
            q[0:3] = st["base_pos"]
            q[3:7] = [quat.x, quat.y, quat.z, quat.w]
        for k in range(n):
            if unbounded[k]:  # continuous joints: q = (cos s, sin s)
                q[qi[k]] = np.cos(st["s"][k])
                q[qi[k] + 1] = np.sin(st["s"][k])
            else:
                q[qi[k]] = st["s"][k]
        nu = np.array(st["nu"])
        nud = np.array(st["nu_dot"])
        S = np.eye(nv)
        if not fixed:
            S[0:3, 0:3] = R.T
            S[3:6, 3:6] = R.T
        Sp = P @ S  # our MIXED -> pinocchio's v
        v = Sp @ nu
        # d/dt of the body-fixed base velocity: S nu_dot + Sdot nu, Sdot nu = (-w_B x v_B, 0)
        sdot = np.zeros(model.nv)
        if not fixed:
            sdot[0:3] = -np.cross(v[3:6], v[0:3])
        a = Sp @ nud + sdot
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        tau = pin.rnea(model, data, q, v, a)
        h = pin.rnea(model, data, q, v, sdot)
        g = pin.computeGeneralizedGravity(model, data, q)
        com = pin.centerOfMass(model, data, q)
        Jcom = pin.jacobianCenterOfMass(model, data, q)
        Ag = pin.computeCentroidalMap(model, data, q)
        # Forward dynamics for the given MIXED generalized forces: tau_pin = Sp^-T tau
        tau_m = np.array(st["tau"])
        acc_pin = pin.aba(model, data, q, v, np.linalg.solve(Sp.T, tau_m))
        res = {
            "aba": np.linalg.solve(Sp, acc_pin - sdot).tolist(),
            "M": (Sp.T @ M @ Sp).tolist(),
            "tau": (Sp.T @ tau).tolist(),
            "h": (Sp.T @ h).tolist(),
            "g": (Sp.T @ g).tolist(),
            "com": com.tolist(),
            "Jcom": (Jcom @ Sp).tolist(),
            "cmm": (Ag @ Sp).tolist(),
            "frames": {},
        }
        pin.computeJointJacobians(model, data, q)
        pin.forwardKinematics(model, data, q, v, sdot)
        pin.updateFramePlacements(model, data)
        for name in req["frames"]:
            fid = model.getFrameId(name)
            oMf = data.oMf[fid]
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            res["frames"][name] = {
                "pos": oMf.translation.tolist(),
                "rot": oMf.rotation.tolist(),
                "J": (J @ Sp).tolist(),
                "jdotnu": np.concatenate([acc.linear, acc.angular]).tolist(),
            }
        out["results"].append(res)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
