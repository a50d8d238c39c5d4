<?xml version="1.0" encoding="UTF-8" ?>
<!DOCTYPE robot PUBLIC "-//YARP//DTD yarprobotinterface 3.0//EN" "http://www.yarp.it/DTD/yarprobotinterfaceV3.0.dtd">
<!--
  The simulated iCub with its head and wrists as a yarprobotinterface robot file:
  `robot-interface \-\-config icub-sim-full.xml` serves what icub-sim-full.toml serves (the same
  ports, parts, axes and sensors; a test checks it): icub-sim.xml's, plus the head part and
  arms to the wrist, the neck and wrists position-controlled.
  The devices are in the files it includes, resolved relative to this one.
-->
<robot name="icubSim" portprefix="icubSim" build="1" xmlns:xi="http://www.w3.org/2001/XInclude">
  <devices>
    <xi:include href="icub-sim/simulator-full.xml" />
    <xi:include href="icub-sim/control-boards-full.xml" />
    <xi:include href="icub-sim/sensors.xml" />
  </devices>
</robot>
