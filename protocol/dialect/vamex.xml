<?xml version="1.0"?>
<!--
  VaMEx balloon-hexrotor dialect: MAVLink common plus the rope telemetry the flight software
  needs for the TVA/PCA augmentations (Bodmer, Krenmayr, Holzapfel 2021).

  common.xml, standard.xml and minimal.xml next to this file are verbatim copies of the ones
  shipped with pymavlink 2.4.50 (pymavlink/dialects/v20/), pinned so that generation runs offline
  and the generated module only changes when someone copies new definitions on purpose.

  Message id range: 61000 - 61099. Ids 42000-42999 belong to icarous.xml (ICAROUS_HEARTBEAT 42000,
  ICAROUS_KINEMATIC_BANDS 42001); all.xml hands out new official ranges from 52100 upwards below
  60000, and storm32/AVSSUAS hold 60000-60099. No definition shipped with pymavlink uses an id
  above 60047, so 61000 clashes with nobody and stays out of the path of future allocations.
-->
<mavlink>
  <include>common.xml</include>
  <messages>
    <message id="61000" name="ROPE_STATE">
      <description>Sent from simulation to autopilot with each HIL_STATE_QUATERNION in lockstep (same time_usec). State of the rope and of the balloon relative to the vehicle (r^RQ = r^Q - r^R and its rate, NED). The balloon's relative position and velocity are the measurement of the oscillation-damping augmentations (TVA, PCA).</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since start of the run), equal to the time_usec of the HIL_STATE_QUATERNION it accompanies.</field>
      <field type="float" name="x" units="m">Balloon position relative to the vehicle, north (r^RQ, NED).</field>
      <field type="float" name="y" units="m">Balloon position relative to the vehicle, east (r^RQ, NED).</field>
      <field type="float" name="z" units="m">Balloon position relative to the vehicle, down (r^RQ, NED); negative when the balloon is above.</field>
      <field type="float" name="vx" units="m/s">Balloon velocity relative to the vehicle, north (v^Q - v^R, NED).</field>
      <field type="float" name="vy" units="m/s">Balloon velocity relative to the vehicle, east (v^Q - v^R, NED).</field>
      <field type="float" name="vz" units="m/s">Balloon velocity relative to the vehicle, down (v^Q - v^R, NED).</field>
      <field type="float" name="length" units="m">Distance between the rope attachment points (|r^RQ|).</field>
      <field type="float" name="tension" units="N">Rope force magnitude (spring-damper oscillator model; zero when slack).</field>
      <field type="float" name="gamma" units="rad">Rope elevation angle gamma_R* = atan(-z^RQ / sqrt(x^RQ^2 + y^RQ^2)), paper eq. (15); pi/2 with the balloon straight above.</field>
      <field type="float" name="chi" units="rad">Rope azimuth angle chi_R* = atan2(y^RQ, x^RQ), paper eq. (15).</field>
    </message>
  </messages>
</mavlink>
