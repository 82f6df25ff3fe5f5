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
  61001-61009 are the sensor messages of issue 11 (61001 BEACON_RANGES, 61002 ROPE_SENSOR,
  61003 SENSOR_STEP, which announces what a lockstep step holds; 61004-61009 free); 61010 is HIL_ACTUATOR_SCALE. The IMU, barometer,
  altimeter and flow camera use the standard HIL_SENSOR (#107), DISTANCE_SENSOR (#132) and
  HIL_OPTICAL_FLOW (#114); their encoding is protocol/codec.py's.

  Frames: NED is the I-frame (x north, y east, z down, origin at the take-off point); B is the
  vehicle's body frame (x forward, y right, z down); the attitude R_IB (B -> NED) is the
  attitude_quaternion of the HIL_STATE_QUATERNION with the same time_usec.

  HIL_ACTUATOR_CONTROLS (common.xml) on this vehicle, the one definition of its scaling:
  controls[i], i = 0..5, is the command of rotor i+1 (azimuths and spin of docs/architecture.md)
  as a fraction of its rated maximum: controls[i] = (omega_c,i / omega_max)^2 in [0, 1], i.e.
  the normalised thrust command T_c,i / T_max (T = k_T omega^2, paper eqs. (1), (40)), as PX4's
  actuator_motors carries a normalised thrust setpoint in [0, 1] per motor. 0 = stopped, 1 = the
  rated maximum rotor speed omega_max (rpm_max of HIL_ACTUATOR_SCALE); a receiver maps it with its
  own model (omega_c,i = omega_max sqrt(controls[i])); values outside [0, 1], NaN or inf are
  refused, never clipped. controls[6..15] are 0 and ignored. (PX4 SITL with THR_MDL_FAC = 1
  would put the rotor-speed fraction sqrt(controls[i]) on the wire; we keep the squared form, in
  which the controller's allocation works, so that float32 rounding happens on the quantity the
  plant integrates.) Both ends state their omega_max: the simulator announces its own in
  HIL_ACTUATOR_SCALE; the autopilot compares it with its own and refuses to arm on a mismatch.

  ESC_STATUS (#291) is a message of MAVLink's common.xml (work in progress there, streamed by PX4
  since v1.12 and shown by QGroundControl) that the pinned common.xml of pymavlink 2.4.50 does not
  carry; it is defined below with common.xml's id, field order and types, so its CRC extra (10)
  and length (57) are the ones PX4 and the ground stations use (tests/test_rotor_telemetry.py).
-->
<mavlink>
  <include>common.xml</include>
  <enums>
    <enum name="ROPE_SENSOR_FLAGS" bitmask="true">
      <description>Validity bits of ROPE_SENSOR.flags (the bits of simulator/sensors/rope_sensors.py's flag word).</description>
      <entry value="1" name="ROPE_SENSOR_ANGLES_VALID">
        <description>gamma and chi hold an encoder reading (NaN when clear: the rope attachment points coincide, no direction).</description>
      </entry>
      <entry value="2" name="ROPE_SENSOR_TENSION_VALID">
        <description>tension holds a load-cell reading (NaN when clear).</description>
      </entry>
      <entry value="4" name="ROPE_SENSOR_TENSION_SATURATED">
        <description>The load cell is at the end of its range: tension is the range limit (+-), the true force is beyond it.</description>
      </entry>
    </enum>
    <enum name="SENSOR_STEP_MESSAGES" bitmask="true">
      <description>Bits of SENSOR_STEP.messages: which sensor messages the simulator sent for that step (each at most once per step).</description>
      <entry value="1" name="SENSOR_STEP_HIL_SENSOR">
        <description>HIL_SENSOR (#107): IMU mean and/or barometer.</description>
      </entry>
      <entry value="2" name="SENSOR_STEP_DISTANCE_SENSOR">
        <description>DISTANCE_SENSOR (#132): laser altimeter.</description>
      </entry>
      <entry value="4" name="SENSOR_STEP_HIL_OPTICAL_FLOW">
        <description>HIL_OPTICAL_FLOW (#114): navigation camera.</description>
      </entry>
      <entry value="8" name="SENSOR_STEP_BEACON_RANGES">
        <description>BEACON_RANGES (61001): radio beacons.</description>
      </entry>
      <entry value="16" name="SENSOR_STEP_ROPE_SENSOR">
        <description>ROPE_SENSOR (61002): rope encoder and load cell.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="291" name="ESC_STATUS">
      <description>ESC information for higher rate streaming (common.xml's definition, id, fields and types unchanged; see the comment at the top of this file). On this vehicle the autopilot sends it at 10 Hz of simulated time, two messages per period (index 0: rotors 1-4, index 4: rotors 5-6), with the rotor speed COMMANDS omega_c,i in rpm: the simulator's measured rotor speeds do not reach the autopilot (docs/processes.md, "Rotor telemetry").</description>
      <field type="uint8_t" name="index" instance="true">Index of the first ESC in this message. minValue = 0, maxValue = 60, increment = 4.</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (UNIX Epoch time or time since system boot). The receiving end can infer timestamp format (since 1.1.1970 or since system boot) by checking for the magnitude of the number.</field>
      <field type="int32_t[4]" name="rpm" units="rpm">Reported motor RPM from each ESC (negative for reverse rotation).</field>
      <field type="float[4]" name="voltage" units="V">Voltage measured from each ESC.</field>
      <field type="float[4]" name="current" units="A">Current measured from each ESC.</field>
    </message>
    <message id="61000" name="ROPE_STATE">
      <description>Sent from simulation to autopilot with each HIL_STATE_QUATERNION in lockstep (same time_usec), and forwarded by the autopilot to ground stations unchanged. State of the rope and of the balloon relative to the vehicle: x..vz are r^RQ = r^Q - r^R and its rate in NED (not rotated into the body frame); gamma and chi are the paper's eq. (15) rope angles of the same r^RQ seen from the body frame B. The balloon's relative position and velocity are the measurement of the oscillation-damping augmentations (TVA, PCA). Reference implementation of gamma and chi: protocol/rotation.py rope_angles.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since start of the run), equal to the time_usec of the HIL_STATE_QUATERNION it accompanies.</field>
      <field type="float" name="x" units="m">Balloon position relative to the vehicle, north (r^RQ, NED).</field>
      <field type="float" name="y" units="m">Balloon position relative to the vehicle, east (r^RQ, NED).</field>
      <field type="float" name="z" units="m">Balloon position relative to the vehicle, down (r^RQ, NED); negative when the balloon is above.</field>
      <field type="float" name="vx" units="m/s">Balloon velocity relative to the vehicle, north (v^Q - v^R, NED).</field>
      <field type="float" name="vy" units="m/s">Balloon velocity relative to the vehicle, east (v^Q - v^R, NED).</field>
      <field type="float" name="vz" units="m/s">Balloon velocity relative to the vehicle, down (v^Q - v^R, NED).</field>
      <field type="float" name="length" units="m">Distance between the rope attachment points (|r^RQ|).</field>
      <field type="float" name="tension" units="N">Rope force magnitude (spring-damper oscillator model; zero when slack).</field>
      <field type="float" name="gamma" units="rad">Rope elevation angle gamma_R* of paper eq. (15) in the BODY frame: with (x_B, y_B, z_B) = R_IB^T (x, y, z) (paper eq. 13, R_IB the attitude of the HIL_STATE_QUATERNION of the same time_usec), gamma = atan2(-z_B, sqrt(x_B^2 + y_B^2)), the angle between the rope and the vehicle's x_B-y_B (rotor) plane, in [-pi/2, pi/2]; pi/2 with the balloon straight above the rotor plane. On a tilted vehicle it differs from the elevation above the horizon, atan2(-z, sqrt(x^2 + y^2)) of the NED fields: with the balloon straight above a vehicle pitched by theta, gamma = pi/2 - theta.</field>
      <field type="float" name="chi" units="rad">Rope azimuth angle chi_R* of paper eq. (15) in the BODY frame: chi = atan2(y_B, x_B), from x_B towards y_B, in [-pi, pi] (the paper prints arctan(y/x); atan2 keeps the quadrant). Meaningless when the rope is near the z_B axis.</field>
    </message>
    <message id="61001" name="BEACON_RANGES">
      <description>Sent from simulation to autopilot when a ranging round of the radio beacons falls due (simulator/sensors/beacons.py, 10 Hz by default), with the other sensor messages of the same lockstep step (same time_usec). One slot per beacon in the order of the beacon file, slots 0..count-1 used: ids[i] names the beacon, ranges[i] is its measured range. The beacon positions are not in the message: the autopilot takes them from the mission or from the same beacon file, by id.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since start of the run) of the step whose state the ranges were measured at.</field>
      <field type="uint8_t" name="count">Number of used slots (0..16); slots count..15 carry id 0 and range NaN and are ignored.</field>
      <field type="uint16_t" name="valid" display="bitmask">Bit i set: ranges[i] is a received range. Bit i clear: beacon ids[i] was not received (out of range, outage, dropout) and ranges[i] is NaN. Bits at or above count are clear.</field>
      <field type="uint8_t[16]" name="ids">Beacon id of each slot (the id of the beacon file, 0..255).</field>
      <field type="float[16]" name="ranges" units="m">Measured range from the vehicle's antenna (the reference point; no lever arm) to beacon ids[i], a distance in the I-frame (frame-free), noise and per-run bias included; NaN when not received (bit i of valid clear). Non-negative when valid.</field>
    </message>
    <message id="61002" name="ROPE_SENSOR">
      <description>Sent from simulation to autopilot when a sample of the rope sensors falls due (simulator/sensors/rope_sensors.py, 100 Hz by default), with the other sensor messages of the same lockstep step (same time_usec): what the vehicle measures of its balloon, a two-axis encoder at the rope attachment point and a load cell. The measurement the balloon estimator uses; ROPE_STATE carries the truth, for logs only. Angles as in ROPE_STATE (paper eq. 15 of r^RQ in the BODY frame B), but measured: true value plus per-run offset, noise and 14-bit quantisation, so gamma may pass pi/2 by a few tenths of a degree.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since start of the run) of the step whose state was sampled.</field>
      <field type="float" name="gamma" units="rad">Measured rope elevation gamma_R* (eq. 15, body frame): the angle between the rope and the x_B-y_B (rotor) plane, positive with the balloon above it; about [-pi/2, pi/2]. NaN when ROPE_SENSOR_ANGLES_VALID is clear.</field>
      <field type="float" name="chi" units="rad">Measured rope azimuth chi_R* (eq. 15, body frame): from x_B towards y_B, in [-pi, pi]. Meaningless near gamma = pi/2 (weight it by cos(gamma)). NaN when ROPE_SENSOR_ANGLES_VALID is clear.</field>
      <field type="float" name="tension" units="N">Measured rope force magnitude (load cell: scale error, offset and noise included, so it may read slightly negative on a slack rope); the range limit when ROPE_SENSOR_TENSION_SATURATED is set. NaN when ROPE_SENSOR_TENSION_VALID is clear.</field>
      <field type="uint8_t" name="flags" enum="ROPE_SENSOR_FLAGS" display="bitmask">Validity and saturation bits (ROPE_SENSOR_FLAGS).</field>
    </message>
    <message id="61003" name="SENSOR_STEP">
      <description>Sent from simulation to autopilot in every lockstep step that has a sensor suite, after that step's sensor messages and just before its HIL_STATE_QUATERNION (same time_usec): the list of the sensor messages of the step. The HIL_STATE_QUATERNION closes the step; an autopilot that flies on its sensors answers it only once every announced message has arrived, and otherwise waits for the simulator's re-send of the whole step (the same messages, byte for byte), so that a lost packet delays a step instead of changing its measurements (docs/processes.md, "Sensor messages"). A simulator without sensors does not send it.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since start of the run) of the step, equal to that of its sensor messages and HIL_STATE_QUATERNION.</field>
      <field type="uint8_t" name="messages" enum="SENSOR_STEP_MESSAGES" display="bitmask">The sensor messages sent for this step (SENSOR_STEP_MESSAGES); 0: none this step.</field>
      <field type="uint8_t" name="count">Number of sensor messages sent for this step (the bits set in messages).</field>
    </message>
    <message id="61010" name="HIL_ACTUATOR_SCALE">
      <description>Sent from simulation to autopilot before the first state of a lockstep run (with the HIL_STATE_QUATERNION of the first time_usec, and again with each re-send of it) and with every simulator HEARTBEAT: the scaling of HIL_ACTUATOR_CONTROLS.controls the simulation decodes with (see the comment at the top of this file: controls[i] = (omega_c,i / omega_max)^2). An autopilot that normalises with another omega_max must not fly: it reports the mismatch (STATUSTEXT, severity CRITICAL, both values and both sources) and refuses to arm (COMMAND_ACK MAV_RESULT_DENIED). The autopilot also sends it to ground stations with its own value, so that a log can turn controls back into rotor speeds.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time of the state it accompanies (0 before the first exchange).</field>
      <field type="float" name="rpm_max" units="rpm">Rated maximum rotor speed omega_max: controls[i] = 1 commands this speed. Positive and finite.</field>
      <field type="uint8_t" name="rotor_count">Number of rotors: controls[0..rotor_count-1] are rotor commands.</field>
      <field type="char[50]" name="source">Where the value comes from, e.g. "vehicles/vamex_hexrotor.toml propulsion.rpm_max" (informational, for the mismatch report).</field>
    </message>
  </messages>
</mavlink>
