<?xml version="1.0" encoding="UTF-8" ?>
<!-- The F/T sensors and the head IMU, on the ports iCub's gazebo configuration names. The
     simulator is one device with every sensor, so each server names its own (ft, imu: ours). -->
<devices>
  <device name="left_leg_hip_multipleanalogsensorsserver" type="multipleanalogsensorsserver">
    <param name="name"> /${portprefix}/left_leg_hip </param>
    <param name="period"> 1 </param>
    <param name="ft"> l_leg_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="right_leg_hip_multipleanalogsensorsserver" type="multipleanalogsensorsserver">
    <param name="name"> /${portprefix}/right_leg_hip </param>
    <param name="period"> 1 </param>
    <param name="ft"> r_leg_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="left_foot_multipleanalogsensorsserver" type="multipleanalogsensorsserver">
    <param name="name"> /${portprefix}/left_foot </param>
    <param name="period"> 1 </param>
    <param name="ft"> l_foot_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="right_foot_multipleanalogsensorsserver" type="multipleanalogsensorsserver">
    <param name="name"> /${portprefix}/right_foot </param>
    <param name="period"> 1 </param>
    <param name="ft"> r_foot_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="left_arm_multipleanalogsensorsserver" type="multipleanalogsensorsserver">
    <param name="name"> /${portprefix}/left_arm </param>
    <param name="period"> 1 </param>
    <param name="ft"> l_arm_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="right_arm_multipleanalogsensorsserver" type="multipleanalogsensorsserver">
    <param name="name"> /${portprefix}/right_arm </param>
    <param name="period"> 1 </param>
    <param name="ft"> r_arm_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <!-- The simulator's true floating-base state (gazebo_basestate behind an analogServer). -->
  <device name="floating_base_analogServer" type="analogServer">
    <param name="name"> /${portprefix}/floating_base/state:o </param>
    <param name="period"> 1 </param>
    <param name="baseLink"> root_link </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="left_leg_analog_o_analogServer" type="analogServer">
    <param name="name"> /${portprefix}/left_leg/analog:o </param>
    <param name="period"> 1 </param>
    <param name="ft"> l_leg_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="right_leg_analog_o_analogServer" type="analogServer">
    <param name="name"> /${portprefix}/right_leg/analog:o </param>
    <param name="period"> 1 </param>
    <param name="ft"> r_leg_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="left_foot_analog_o_analogServer" type="analogServer">
    <param name="name"> /${portprefix}/left_foot/analog:o </param>
    <param name="period"> 1 </param>
    <param name="ft"> l_foot_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="right_foot_analog_o_analogServer" type="analogServer">
    <param name="name"> /${portprefix}/right_foot/analog:o </param>
    <param name="period"> 1 </param>
    <param name="ft"> r_foot_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="left_arm_analog_o_analogServer" type="analogServer">
    <param name="name"> /${portprefix}/left_arm/analog:o </param>
    <param name="period"> 1 </param>
    <param name="ft"> l_arm_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="right_arm_analog_o_analogServer" type="analogServer">
    <param name="name"> /${portprefix}/right_arm/analog:o </param>
    <param name="period"> 1 </param>
    <param name="ft"> r_arm_ft </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="head_inertials_multipleanalogsensorsserver" type="multipleanalogsensorsserver">
    <param name="name"> /${portprefix}/head/inertials </param>
    <param name="period"> 1 </param>
    <param name="imu"> head_imu </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
  <device name="inertial_inertial" type="inertial">
    <param name="name"> /${portprefix}/inertial </param>
    <param name="period"> 1 </param>
    <param name="imu"> head_imu </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="sensors"> icub </elem>
      </paramlist>
    </action>
  </device>
</devices>
