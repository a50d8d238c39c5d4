<?xml version="1.0" encoding="UTF-8" ?>
<!-- The control boards of the simulated iCub with its head and wrists (control-boards.xml's,
     with the head part and arms to the wrist), as iCub's: a controlboardremapper picks each part's joints from the
     simulator by name, and a controlBoard_nws_yarp serves it as /${portprefix}/<part>. The
     left leg is served by a controlboardwrapper2 instead, its joints by index ranges
     (wrapper axes 0-5 are the simulator's 11-16), as real iCub files do. -->
<devices>
  <device name="torso_remapper" type="controlboardremapper">
    <param name="axesNames"> (torso_yaw torso_roll torso_pitch) </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="simulator"> icub </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="5" type="detach" />
  </device>
  <device name="torso_wrapper" type="controlBoard_nws_yarp">
    <param name="name"> /${portprefix}/torso </param>
    <param name="period"> 0.001 </param>
    <action phase="startup" level="10" type="attach">
      <paramlist name="networks">
        <elem name="board"> torso_remapper </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="10" type="detach" />
  </device>
  <device name="head_remapper" type="controlboardremapper">
    <param name="axesNames"> (neck_pitch neck_roll neck_yaw) </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="simulator"> icub </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="5" type="detach" />
  </device>
  <device name="head_wrapper" type="controlBoard_nws_yarp">
    <param name="name"> /${portprefix}/head </param>
    <param name="period"> 0.001 </param>
    <action phase="startup" level="10" type="attach">
      <paramlist name="networks">
        <elem name="board"> head_remapper </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="10" type="detach" />
  </device>
  <device name="left_arm_remapper" type="controlboardremapper">
    <param name="axesNames"> (l_shoulder_pitch l_shoulder_roll l_shoulder_yaw l_elbow l_wrist_prosup l_wrist_pitch l_wrist_yaw) </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="simulator"> icub </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="5" type="detach" />
  </device>
  <device name="left_arm_wrapper" type="controlBoard_nws_yarp">
    <param name="name"> /${portprefix}/left_arm </param>
    <param name="period"> 0.001 </param>
    <action phase="startup" level="10" type="attach">
      <paramlist name="networks">
        <elem name="board"> left_arm_remapper </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="10" type="detach" />
  </device>
  <device name="right_arm_remapper" type="controlboardremapper">
    <param name="axesNames"> (r_shoulder_pitch r_shoulder_roll r_shoulder_yaw r_elbow r_wrist_prosup r_wrist_pitch r_wrist_yaw) </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="simulator"> icub </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="5" type="detach" />
  </device>
  <device name="right_arm_wrapper" type="controlBoard_nws_yarp">
    <param name="name"> /${portprefix}/right_arm </param>
    <param name="period"> 0.001 </param>
    <action phase="startup" level="10" type="attach">
      <paramlist name="networks">
        <elem name="board"> right_arm_remapper </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="10" type="detach" />
  </device>
  <device name="left_leg_wrapper" type="controlboardwrapper2">
    <param name="name"> /${portprefix}/left_leg </param>
    <param name="period"> 1 </param>
    <param name="joints"> 6 </param>
    <paramlist name="networks">
      <elem name="left_leg_joints"> 0 5 11 16 </elem>
    </paramlist>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="left_leg_joints"> icub </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="5" type="detach" />
  </device>
  <device name="right_leg_remapper" type="controlboardremapper">
    <param name="axesNames"> (r_hip_pitch r_hip_roll r_hip_yaw r_knee r_ankle_pitch r_ankle_roll) </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="simulator"> icub </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="5" type="detach" />
  </device>
  <device name="right_leg_wrapper" type="controlBoard_nws_yarp">
    <param name="name"> /${portprefix}/right_leg </param>
    <param name="period"> 0.001 </param>
    <action phase="startup" level="10" type="attach">
      <paramlist name="networks">
        <elem name="board"> right_leg_remapper </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="10" type="detach" />
  </device>
  <device name="all_joints_remapper" type="controlboardremapper">
    <param name="axesNames"> (torso_pitch torso_roll torso_yaw l_shoulder_pitch l_shoulder_roll l_shoulder_yaw l_elbow r_shoulder_pitch r_shoulder_roll r_shoulder_yaw r_elbow l_hip_pitch l_hip_roll l_hip_yaw l_knee l_ankle_pitch l_ankle_roll r_hip_pitch r_hip_roll r_hip_yaw r_knee r_ankle_pitch r_ankle_roll) </param>
    <action phase="startup" level="5" type="attach">
      <paramlist name="networks">
        <elem name="simulator"> icub </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="5" type="detach" />
  </device>
  <device name="all_joints_wrapper" type="controlBoard_nws_yarp">
    <param name="name"> /${portprefix}/all_joints </param>
    <param name="period"> 0.001 </param>
    <action phase="startup" level="10" type="attach">
      <paramlist name="networks">
        <elem name="board"> all_joints_remapper </elem>
      </paramlist>
    </action>
    <action phase="shutdown" level="10" type="detach" />
  </device>
</devices>
