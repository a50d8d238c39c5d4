<?xml version="1.0" encoding="UTF-8" ?>
<!-- The simulated iCub (icub-models' iCubGazeboV2_5, 1 kHz, standing on both feet) with its
     neck and wrists (the thesis's 23 joints, then the 9), its joints in position mode holding
     the initial pose; and how its server runs (ours: YARP has no
     equivalent of the lockstep clock or the safety layer). -->
<devices>
  <device name="icub" type="sim_icub">
    <param name="start_mode"> position </param>
    <param name="joints"> (torso_pitch torso_roll torso_yaw l_shoulder_pitch l_shoulder_roll l_shoulder_yaw l_elbow r_shoulder_pitch r_shoulder_roll r_shoulder_yaw r_elbow l_hip_pitch l_hip_roll l_hip_yaw l_knee l_ankle_pitch l_ankle_roll r_hip_pitch r_hip_roll r_hip_yaw r_knee r_ankle_pitch r_ankle_roll neck_pitch neck_roll neck_yaw l_wrist_prosup l_wrist_pitch l_wrist_yaw r_wrist_prosup r_wrist_pitch r_wrist_yaw) </param>
    <group name="serve">
      <!-- lockstep: the simulation advances only when a client steps /clock/rpc -->
      <param name="clock"> lockstep </param>
      <param name="clock_port"> /clock </param>
      <param name="republish"> 0.005 </param>
      <group name="safety">
        <param name="watchdog_timeout"> 0.05 </param>
        <group name="streaming">
          <param name="count"> 10 </param>
          <param name="min_rate_hz"> 20.0 </param>
        </group>
        <group name="safe_mode">
          <param name="kind"> position_hold </param>
        </group>
        <param name="velocity_timeout"> 0.1 </param>
        <param name="lease"> false </param>
      </group>
    </group>
  </device>
</devices>
