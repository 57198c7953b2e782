<?xml version="1.0"?>
<!--
  ehgo-companion motor-command bridge: companion computer <-> flight-controller bridge module.

  Field meanings, units, the state machine and the mapping onto PX4 are documented in
  docs/bridge-protocol.md. After editing this file run `python -m firmware_bridge.generate`
  and commit the regenerated firmware_bridge/generated/ehgo_bridge.py with it (a test fails
  when the two drift apart).

  Message ids 53000-53001: free in common.xml, ardupilotmega.xml and every other dialect
  that pymavlink ships (checked by tests/test_firmware_bridge_dialect.py).
-->
<mavlink>
  <include>common.xml</include>
  <enums>
    <enum name="EHGO_MOTOR_COMMAND_FLAGS" bitmask="true">
      <description>Bits of MOTOR_COMMAND.flags. A bridge rejects a command with any bit set that it does not define.</description>
      <entry value="1" name="EHGO_MOTOR_COMMAND_FLAGS_FAILURE_RECOVERY">
        <description>The companion's rotor-failure recovery is active: one or more rotors are treated as failed and the outputs are deliberately asymmetric. Informational for the flight controller (logged, echoed in BRIDGE_STATUS.last_command_flags); it does not change how the command is applied.</description>
      </entry>
    </enum>
    <enum name="EHGO_BRIDGE_STATE">
      <description>State of the flight-controller bridge (BRIDGE_STATUS.state).</description>
      <entry value="0" name="EHGO_BRIDGE_STATE_DISARMED">
        <description>Disarmed: the outputs are the disarmed value; every command is rejected.</description>
      </entry>
      <entry value="1" name="EHGO_BRIDGE_STATE_ARMED_FC_CONTROL">
        <description>Armed, the flight controller's own controller drives the motors: companion control is not selected, or it is selected and the first command of the session has not arrived yet.</description>
      </entry>
      <entry value="2" name="EHGO_BRIDGE_STATE_COMPANION_CONTROL">
        <description>Armed, companion control selected, and the outputs are the last accepted MOTOR_COMMAND.</description>
      </entry>
      <entry value="3" name="EHGO_BRIDGE_STATE_HANDED_BACK_STALE">
        <description>Companion control is still selected but the command stream went stale (no accepted command within the stale timeout): the flight controller's own controller drives the motors, and commands are rejected until companion control is selected again (or the vehicle is disarmed and re-armed).</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="53000" name="MOTOR_COMMAND">
      <description>Per-motor command from the companion computer to the flight-controller bridge, sent once per control tick. Used channels are 0..count-1; for each, pwm (when non-zero) is the command, otherwise setpoint is mapped onto the bridge's PWM limits. Unused channels must carry setpoint NaN and pwm 0.</description>
      <field type="uint8_t" name="target_system">System ID of the flight controller.</field>
      <field type="uint8_t" name="target_component">Component ID of the flight controller.</field>
      <field type="uint32_t" name="seq">Command sequence number, strictly increasing within one companion-control session (no wrap-around).</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp of the attitude sample this command was computed from (the companion's clock). Echoed in BRIDGE_STATUS.last_command_time_usec.</field>
      <field type="float[12]" name="setpoint" invalid="[NaN]">Normalized motor setpoints, PX4 actuator_motors convention: reversible motor -1 (full reverse) .. 0 (stopped, ESC centre) .. 1 (full forward); unidirectional motor 0 (lower PWM limit) .. 1 (upper PWM limit). Must be finite on used channels, NaN on unused ones.</field>
      <field type="uint16_t[12]" name="pwm" units="us" invalid="[0]">Pulse width per motor. Non-zero: the command for that channel, clamped to the bridge's PWM limits (setpoint is then informational). 0: derive the pulse from setpoint. Must be 0 on unused channels.</field>
      <field type="uint8_t" name="count">Number of motors used (channels 0..count-1); must equal the bridge's configured motor count.</field>
      <field type="uint16_t" name="flags" enum="EHGO_MOTOR_COMMAND_FLAGS" display="bitmask">Command flags.</field>
    </message>
    <message id="53001" name="BRIDGE_STATUS">
      <description>Status of the flight-controller bridge, sent to the companion at 10-50 Hz. Counters are cumulative since the bridge started, saturate at UINT32_MAX, and count every rejected command once, under the first failing check in this order: wrong target, malformed, non-finite, not armed, not in companion control, out of order.</description>
      <field type="uint64_t" name="time_usec" units="us">Flight-controller time of this status (monotonic, since boot).</field>
      <field type="uint8_t" name="state" enum="EHGO_BRIDGE_STATE">Bridge state.</field>
      <field type="uint8_t" name="armed">1 when the vehicle is armed, else 0.</field>
      <field type="uint8_t" name="companion_mode">1 when the flight controller has companion control selected (it may still be handed back, see state), else 0.</field>
      <field type="uint16_t[12]" name="applied_pwm" units="us" invalid="[0]">Pulse width the bridge applies to each motor at this instant: the disarmed value when disarmed, the last accepted command in COMPANION_CONTROL, 0 when the flight controller's own controller drives the motors and on unused channels.</field>
      <field type="float[12]" name="applied_setpoint" invalid="[NaN]">applied_pwm as a normalized setpoint (the actuator_motors value a PX4 module would publish); NaN where applied_pwm is the disarmed value or 0.</field>
      <field type="uint32_t" name="last_seq">seq of the last accepted command in this session; 0 when none (see last_command_age_ms).</field>
      <field type="uint64_t" name="last_command_time_usec" units="us">time_usec of the last accepted command in this session; 0 when none.</field>
      <field type="uint32_t" name="last_command_age_ms" units="ms" invalid="UINT32_MAX">Time since the last accepted command was received, saturating at UINT32_MAX - 1; UINT32_MAX when no command has been accepted in this session.</field>
      <field type="uint16_t" name="last_command_flags" enum="EHGO_MOTOR_COMMAND_FLAGS" display="bitmask">flags of the last accepted command in this session; 0 when none.</field>
      <field type="uint32_t" name="accepted">Commands accepted.</field>
      <field type="uint32_t" name="rejected_wrong_target">Commands rejected: target_system/target_component are not this flight controller's.</field>
      <field type="uint32_t" name="rejected_malformed">Commands rejected: count differs from the configured motor count, an undefined flag bit is set, or an unused channel is not (setpoint NaN, pwm 0).</field>
      <field type="uint32_t" name="rejected_nonfinite">Commands rejected: a used channel's setpoint is NaN or infinite.</field>
      <field type="uint32_t" name="rejected_not_armed">Commands rejected: the vehicle is disarmed.</field>
      <field type="uint32_t" name="rejected_not_in_mode">Commands rejected: companion control is not selected, or the bridge has handed back after a stale stream.</field>
      <field type="uint32_t" name="rejected_out_of_order">Commands rejected: seq not greater than the last accepted seq of this session.</field>
      <field type="uint32_t" name="clamped">Channel values clamped to the PWM limits (one per channel per accepted command).</field>
      <field type="uint32_t" name="stale_handbacks">Times the bridge handed control back because no command was accepted within the stale timeout.</field>
      <field type="uint16_t" name="stale_timeout_ms" units="ms">Configured stale timeout.</field>
      <field type="uint8_t" name="n_motors">Configured motor count.</field>
      <field type="uint8_t" name="reversible">1 when the motors are configured reversible (3D ESCs), else 0.</field>
      <field type="uint16_t" name="pwm_min_us" units="us">Configured lower PWM limit.</field>
      <field type="uint16_t" name="pwm_max_us" units="us">Configured upper PWM limit.</field>
      <field type="uint16_t" name="disarmed_pwm_us" units="us">Configured disarmed pulse width.</field>
    </message>
  </messages>
</mavlink>
