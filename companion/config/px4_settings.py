"""The vehicle file's `[px4]` table: how the PX4 flight controller beside the companion is
set up (outputs, links, failsafes, estimator), validated.

Every value `companion px4-params` writes that is not derived from the airframe itself
(rotor geometry, rotor count, reversible ESCs) comes from here, with the defaults below;
docs/files.md lists the keys. The table is optional: a vehicle file without it gets the
defaults, and the output range defaults to the ESC's own pulse limits (`[esc] pwm_min_us`,
`pwm_max_us`), so the PX4 output stage maps normalized control onto the pulses the
calibrated ESC map was measured with.

Pure: a `Table` in, a frozen `Px4Settings` out (`parse_px4_table`).
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.config.validated_toml import Table

# COM_OBL_RC_ACT values (PX4 commander): what PX4 does when the offboard stream is lost.
OFFBOARD_LOSS_ACTIONS: dict[str, int] = {
    "position": 0, "altitude": 1, "manual": 2, "return": 3, "land": 4, "hold": 5, "terminate": 6, "disarm": 7,
}
# UXRCE_DDS_CFG / MAV_n_CONFIG serial-port codes and the SER_* baud parameter of each port
SERIAL_PORTS: dict[str, tuple[int, str]] = {
    "TELEM1": (101, "SER_TEL1_BAUD"), "TELEM2": (102, "SER_TEL2_BAUD"), "TELEM3": (103, "SER_TEL3_BAUD"),
}
# EKF2_EV_CTRL bits (external vision aiding)
EV_HORIZONTAL, EV_VERTICAL, EV_VELOCITY, EV_YAW = 1, 2, 4, 8
EKF2_HGT_REF_BARO, EKF2_HGT_REF_VISION = 0, 3

# COM_OF_LOSS_T: PX4 holds the last ActuatorMotors until the OffboardControlMode stream is this
# old, with no control loop running: short, but five periods of the DDS link's 10 Hz
# pre-flight keepalive (companion.links.fc.dds.KEEPALIVE_HZ), so a late sample is no loss
DEFAULT_OFFBOARD_LOSS_TIMEOUT_S = 0.5
DEFAULT_OFFBOARD_LOSS_ACTION = "hold"
DEFAULT_DDS_PORT = "TELEM2"
DEFAULT_DDS_BAUD = 921600
UNIDIRECTIONAL_DISARMED_US = 1000  # PWM_MAIN_DIS default of a one-direction ESC (the bridge's too)


@dataclass(frozen=True)
class Px4Settings:
    """The PX4 set-up a vehicle flies with. Pulses in us, times in s."""

    sys_id: int = 1  # MAV_SYS_ID: the flight controller's MAVLink system id (DDS target_system)
    pwm_min_us: float | None = None  # PWM_MAIN_MINn; None: the ESC's pwm_min_us
    pwm_max_us: float | None = None  # PWM_MAIN_MAXn; None: the ESC's pwm_max_us
    disarmed_us: float | None = None  # PWM_MAIN_DISn; None: the centre (3D ESC) or 1000 us
    failsafe_us: float | None = None  # PWM_MAIN_FAILn; None: the disarmed pulse
    offboard_loss_timeout_s: float = DEFAULT_OFFBOARD_LOSS_TIMEOUT_S  # COM_OF_LOSS_T
    offboard_loss_action: str = DEFAULT_OFFBOARD_LOSS_ACTION  # COM_OBL_RC_ACT, by name
    dds_port: str = DEFAULT_DDS_PORT  # UXRCE_DDS_CFG: the serial port of the uXRCE-DDS client
    dds_baud: int = DEFAULT_DDS_BAUD  # SER_TELn_BAUD of that port
    dds_domain: int = 0  # UXRCE_DDS_DOM_ID
    dds_localhost: bool = True  # UXRCE_DDS_PTCFG = 1: the agent's DDS participant stays on localhost
    vision_yaw: bool = True  # EKF2_EV_CTRL bit 3: fuse the mocap heading (no magnetometer indoors)
    vision_height: bool = True  # EKF2_HGT_REF = vision (3) rather than the barometer (0)
    vision_delay_ms: float = 0.0  # EKF2_EV_DELAY: mocap capture to arrival at PX4 (ms)

    @property
    def offboard_loss_action_code(self) -> int:
        """COM_OBL_RC_ACT as PX4 numbers it."""
        return OFFBOARD_LOSS_ACTIONS[self.offboard_loss_action]

    @property
    def ev_ctrl(self) -> int:
        """EKF2_EV_CTRL: horizontal and vertical position, and the heading when `vision_yaw`."""
        return EV_HORIZONTAL | EV_VERTICAL | (EV_YAW if self.vision_yaw else 0)

    def resolved(self, reversible: bool, esc_min_us: float, esc_max_us: float) -> "Px4Settings":
        """A copy with every pulse default filled in from the ESC's limits."""
        from dataclasses import replace

        lo = esc_min_us if self.pwm_min_us is None else self.pwm_min_us
        hi = esc_max_us if self.pwm_max_us is None else self.pwm_max_us
        dis = self.disarmed_us
        if dis is None:
            dis = float(int(lo + hi) // 2) if reversible else float(UNIDIRECTIONAL_DISARMED_US)
        fail = dis if self.failsafe_us is None else self.failsafe_us
        return replace(self, pwm_min_us=lo, pwm_max_us=hi, disarmed_us=dis, failsafe_us=fail)


def parse_px4_table(px4: Table, *, reversible: bool, esc_min_us: float, esc_max_us: float) -> Px4Settings:
    """Read and check the `[px4]` table (possibly empty); the pulse defaults come from the
    ESC's limits (`esc_min_us`, `esc_max_us`, us) and `reversible` (3D ESCs)."""
    d = Px4Settings()
    sys_id = px4.integer("sys_id", d.sys_id, lo=1, hi=254)
    lo = px4.number("pwm_min_us", esc_min_us, lo=500.0, hi=2500.0)
    hi = px4.number("pwm_max_us", esc_max_us, lo=500.0, hi=2500.0)
    if hi <= lo:
        raise px4.error("pwm_max_us", f"must exceed pwm_min_us ({lo:g}), got {hi:g}")
    for key, value in (("pwm_min_us", lo), ("pwm_max_us", hi)):
        if value != round(value):
            raise px4.error(key, f"PX4 takes whole microseconds, got {value:g}")
    default_dis = float(int(lo + hi) // 2) if reversible else float(UNIDIRECTIONAL_DISARMED_US)
    dis = px4.number("disarmed_us", default_dis, lo=0.0, hi=2500.0)
    if reversible and not lo <= dis <= hi:
        raise px4.error("disarmed_us", f"a 3D ESC stops at the centre: must lie in [{lo:g}, {hi:g}], got {dis:g}")
    if not reversible and dis > lo:
        raise px4.error("disarmed_us", f"must not exceed pwm_min_us ({lo:g}) or a disarmed motor spins, got {dis:g}")
    fail = px4.number("failsafe_us", dis, lo=0.0, hi=2500.0)
    if (reversible and not lo <= fail <= hi) or (not reversible and fail > lo):
        raise px4.error("failsafe_us", f"must stop the motor like disarmed_us ({dis:g}), got {fail:g}")
    loss_t = px4.number("offboard_loss_timeout_s", d.offboard_loss_timeout_s, lo=0.01, hi=60.0)
    action = px4.string("offboard_loss_action", d.offboard_loss_action, choices=OFFBOARD_LOSS_ACTIONS)
    port = px4.string("dds_port", d.dds_port, choices=SERIAL_PORTS)
    baud = px4.integer("dds_baud", d.dds_baud, lo=9600, hi=3_000_000)
    domain = px4.integer("dds_domain", d.dds_domain, lo=0, hi=232)
    localhost = px4.boolean("dds_localhost", d.dds_localhost)
    vision_yaw = px4.boolean("vision_yaw", d.vision_yaw)
    vision_height = px4.boolean("vision_height", d.vision_height)
    delay = px4.number("vision_delay_ms", d.vision_delay_ms, lo=0.0, hi=300.0)
    px4.finish()
    return Px4Settings(sys_id=sys_id, pwm_min_us=lo, pwm_max_us=hi, disarmed_us=dis, failsafe_us=fail,
                       offboard_loss_timeout_s=loss_t, offboard_loss_action=action, dds_port=port, dds_baud=baud,
                       dds_domain=domain, dds_localhost=localhost, vision_yaw=vision_yaw, vision_height=vision_height,
                       vision_delay_ms=delay)
