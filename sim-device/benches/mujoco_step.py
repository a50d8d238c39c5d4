"""MuJoCo stepping the same iCub (iCubGazeboV2_5 from icub-models, reduced to the thesis's 23
joints, free-floating, every link's convex hull touching only the floor, dt = 1 ms), standing
in the same home pose: the independent baseline beside `cargo bench -p sim-device --bench
device_step`. Run both back to back with `bash sim-device/benches/compare.sh`.

MuJoCo holds the pose with its own position actuators (PD in C, no gravity compensation),
so the comparison is of the physics step alone: this is the figure to put beside the plain
rapier step, not beside the full device.

Needs `pip install mujoco icub-models`. Prints one JSON line.
"""

import json
import statistics
import sys
import time

import mujoco

THESIS_JOINTS = [
    "torso_pitch", "torso_roll", "torso_yaw",
    "l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow",
    "r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow",
    "l_hip_pitch", "l_hip_roll", "l_hip_yaw", "l_knee", "l_ankle_pitch", "l_ankle_roll",
    "r_hip_pitch", "r_hip_roll", "r_hip_yaw", "r_knee", "r_ankle_pitch", "r_ankle_roll",
]
# sim_device::SimConfig::home_pose
HOME = {}
for side in "lr":
    for j, v in [("shoulder_pitch", -0.5), ("shoulder_roll", 0.4), ("shoulder_yaw", 0.0), ("elbow", 0.8),
                 ("hip_pitch", 0.2), ("knee", -0.35), ("ankle_pitch", -0.15)]:
        HOME[f"{side}_{j}"] = v


def find_urdf():
    import icub_models
    path = icub_models.get_model_file("iCubGazeboV2_5")
    share = str(path).split("/iCub/robots/")[0]
    return str(path), share


def build():
    path, share = find_urdf()
    text = open(path).read().replace("package://", share + "/")
    text = text.replace(
        "<robot name=\"iCub\">",
        "<robot name=\"iCub\"><mujoco><compiler discardvisual=\"true\" fusestatic=\"true\" strippath=\"false\"/></mujoco>",
        1,
    )
    spec = mujoco.MjSpec.from_string(text)
    for j in list(spec.joints):
        if j.name not in THESIS_JOINTS:
            spec.delete(j)
    root = spec.worldbody.first_body()
    root.add_freejoint()
    for g in spec.geoms:
        g.contype, g.conaffinity, g.friction = 1, 0, [1.0, 0.005, 0.0001]
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[10, 10, 0.1], contype=0, conaffinity=1,
                            friction=[1.0, 0.005, 0.0001])
    for name in THESIS_JOINTS:
        leg = any(k in name for k in ("hip", "knee", "ankle", "torso"))
        kp = 600.0 if leg else 60.0
        spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gainprm=[kp] + [0] * 9, biasprm=[0, -kp, -kp / 40.0] + [0] * 7,
                          biastype=mujoco.mjtBias.mjBIAS_AFFINE)
    spec.option.timestep = 0.001
    m = spec.compile()
    return m


def main():
    m = build()
    d = mujoco.MjData(m)
    for name in THESIS_JOINTS:
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        d.qpos[m.jnt_qposadr[jid]] = HOME.get(name, 0.0)
        d.ctrl[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)] = HOME.get(name, 0.0)
    # Start with the lowest collision point on the floor: bisect the root height between
    # penetrating and clear.
    lo, hi = 0.0, 2.0
    for _ in range(40):
        d.qpos[2] = 0.5 * (lo + hi)
        mujoco.mj_forward(m, d)
        if d.ncon > 0 and min(d.contact.dist[: d.ncon]) < 0:
            lo = d.qpos[2]
        else:
            hi = d.qpos[2]
    d.qpos[2] = start = hi
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=1000)
    rounds, steps = 7, 1500
    rates = []
    for _ in range(rounds):
        t = time.perf_counter()
        mujoco.mj_step(m, d, nstep=steps)
        rates.append(steps / (time.perf_counter() - t))
    out = {
        "engine": "MuJoCo " + mujoco.__version__,
        "steps_per_s": statistics.median(rates),
        "real_time_factor": statistics.median(rates) / 1000.0,
        "dofs": int(m.nv),
        "contacts": int(d.ncon),
        "start_height_m": start,
        "base_height_m": float(d.qpos[2]),
        "solver": "default (Newton, pyramidal cone)",
    }
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()
