#!/usr/bin/env python3
"""Saves Pinocchio's model of the 23-DoF floating-base iCub (icub-models' iCubGazeboV2_5, the
thesis's joints, the others locked at zero: the model `model_bench` times) with Pinocchio's
own text serialization, for the C++ timing program in pinocchio_cpp/.
    python3 wbi/benches/pinocchio_model.py OUT.txt"""
import sys
import pinocchio as pin
import icub_models

JOINTS = ["torso_pitch", "torso_roll", "torso_yaw", "l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow",
          "r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow", "l_hip_pitch", "l_hip_roll", "l_hip_yaw",
          "l_knee", "l_ankle_pitch", "l_ankle_roll", "r_hip_pitch", "r_hip_roll", "r_hip_yaw", "r_knee", "r_ankle_pitch",
          "r_ankle_roll"]
full = pin.buildModelFromUrdf(icub_models.get_model_file("iCubGazeboV2_5"), pin.JointModelFreeFlyer())
lock = [j for j in range(1, full.njoints) if full.names[j] not in JOINTS and full.joints[j].nv == 1]
m = pin.buildReducedModel(full, lock, pin.neutral(full))
m.saveToText(sys.argv[1])
print(f"{sys.argv[1]}: nv = {m.nv}, {m.nframes} frames, joints "
      + " ".join(sorted({m.joints[j].shortname() for j in range(1, m.njoints)})), file=sys.stderr)
