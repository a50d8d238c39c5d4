#!/usr/bin/env python3
"""Pinocchio's model of the 23-DoF floating-base iCub: icub-models' iCubGazeboV2_5, the
thesis's joints kept, the others locked at zero. It is the model `model_bench` times.
`reduced_model()` builds it (also for pinocchio_timings.py). Run as a script, it saves the
model with Pinocchio's own text serialization, for the C++ timing program in pinocchio_cpp/.
    python3 wbi/benches/pinocchio_model.py OUT.txt"""
import sys

import icub_models
import pinocchio as pin

JOINTS = ["torso_pitch", "torso_roll", "torso_yaw", "l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow",
          "r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow", "l_hip_pitch", "l_hip_roll", "l_hip_yaw",
          "l_knee", "l_ankle_pitch", "l_ankle_roll", "r_hip_pitch", "r_hip_roll", "r_hip_yaw", "r_knee", "r_ankle_pitch",
          "r_ankle_roll"]


def reduced_model():
    """The reduced iCub model, free-flyer base."""
    full = pin.buildModelFromUrdf(str(icub_models.get_model_file("iCubGazeboV2_5")), pin.JointModelFreeFlyer())
    lock = [j for j in range(1, full.njoints) if full.names[j] not in JOINTS and full.joints[j].nv == 1]
    return pin.buildReducedModel(full, lock, pin.neutral(full))


if __name__ == "__main__":
    m = reduced_model()
    m.saveToText(sys.argv[1])
    print(f"{sys.argv[1]}: nv = {m.nv}, {m.nframes} frames, joints "
          + " ".join(sorted({m.joints[j].shortname() for j in range(1, m.njoints)})), file=sys.stderr)
