<?xml version="1.0" encoding="UTF-8" ?>
<!-- The simulated iCub (icub-models' iCubGazeboV2_5, 1 kHz, standing on both feet), its joints
     in position mode holding the initial pose; and how its server runs (ours: YARP has no
     equivalent of the lockstep clock or the safety layer). -->
<devices>
  <device name="icub" type="sim_icub">
    <param name="start_mode"> position </param>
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
