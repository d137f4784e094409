"""PX4 parameters sitl_mock's controllers and commander use, with PX4's defaults.

Every field is a PX4 parameter: the field name is the PX4 name in lower case
(``mc_rollrate_p`` is ``MC_ROLLRATE_P``), the default is PX4's default on current
``main`` (the module's ``*_params.yaml``; ranges are PX4's min/max where it
declares them) unless a comment says otherwise.  Values the reference recording
read back from PX4 SITL (tests/data/px4_reference/README.md §2) are marked
"rec. §2".  Integer (enum/boolean) parameters are ``int`` fields; PARAM_VALUE
encodes them as INT32, the rest as REAL32 (:meth:`Px4Params.param_type`).

EKF2 external-vision parameters (``EKF2_EV_*``, ``EKF2_EV?_*``, ``EKF2_HGT_REF``,
``EKF2_NOAID_TOUT``, ``EKF2_ACC_NOISE``) are PX4 main's ``ekf2/params_external_vision.yaml``
and ``ekf2/module.yaml``: on main EKF2_EV_CTRL defaults to 0 (vision fusion off until
the user sets it; older releases are reported to ship 15) and EKF2_EVA_NOISE to 0.1 rad.  They
drive :mod:`sitl_mock.vision_fusion`.

YAML section ``px4`` (lower-case names) overrides the defaults; unknown keys and
out-of-range values are errors naming the file and key (:mod:`nrd.core.config`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from nrd.core.config import ConfigError, bounded, check_ranges, from_mapping, load_yaml

__all__ = ["Px4Params", "load_px4_params", "MAV_PARAM_TYPE_INT32", "MAV_PARAM_TYPE_REAL32"]

#: MAVLink MAV_PARAM_TYPE of PARAM_VALUE.param_type
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

_INF = None  # no upper bound declared by PX4


@dataclass(frozen=True)
class Px4Params:
    """PX4 parameter store (defaults = PX4 ``main``); see the module docstring."""

    # --- mc_rate_control (mc_rate_control_params.yaml) --------------------------------------
    mc_rollrate_p: float = bounded(0.15, 0.01, 0.5, doc="MC_ROLLRATE_P, default 0.15")
    mc_rollrate_i: float = bounded(0.2, 0.0, _INF, doc="MC_ROLLRATE_I, default 0.2")
    mc_rollrate_d: float = bounded(0.003, 0.0, 0.01, doc="MC_ROLLRATE_D, default 0.003")
    mc_rollrate_ff: float = bounded(0.0, 0.0, _INF, doc="MC_ROLLRATE_FF, default 0")
    mc_rollrate_k: float = bounded(1.0, 0.01, 5.0, doc="MC_ROLLRATE_K, default 1.0")
    mc_rr_int_lim: float = bounded(0.3, 0.0, _INF, doc="MC_RR_INT_LIM, default 0.3")
    mc_pitchrate_p: float = bounded(0.15, 0.01, 0.6, doc="MC_PITCHRATE_P, default 0.15")
    mc_pitchrate_i: float = bounded(0.2, 0.0, _INF, doc="MC_PITCHRATE_I, default 0.2")
    mc_pitchrate_d: float = bounded(0.003, 0.0, _INF, doc="MC_PITCHRATE_D, default 0.003")
    mc_pitchrate_ff: float = bounded(0.0, 0.0, _INF, doc="MC_PITCHRATE_FF, default 0")
    mc_pitchrate_k: float = bounded(1.0, 0.01, 5.0, doc="MC_PITCHRATE_K, default 1.0")
    mc_pr_int_lim: float = bounded(0.3, 0.0, _INF, doc="MC_PR_INT_LIM, default 0.3")
    mc_yawrate_p: float = bounded(0.2, 0.0, 0.6, doc="MC_YAWRATE_P, default 0.2")
    mc_yawrate_i: float = bounded(0.1, 0.0, _INF, doc="MC_YAWRATE_I, default 0.1")
    mc_yawrate_d: float = bounded(0.0, 0.0, _INF, doc="MC_YAWRATE_D, default 0")
    mc_yawrate_ff: float = bounded(0.0, 0.0, _INF, doc="MC_YAWRATE_FF, default 0")
    mc_yawrate_k: float = bounded(1.0, 0.01, 5.0, doc="MC_YAWRATE_K, default 1.0")
    mc_yr_int_lim: float = bounded(0.3, 0.0, _INF, doc="MC_YR_INT_LIM, default 0.3")
    mc_yaw_tq_cutoff: float = bounded(2.0, 0.0, 10.0, unit="Hz", doc="MC_YAW_TQ_CUTOFF, default 2 Hz (yaw torque lowpass)")

    # --- mc_att_control (mc_att_control_params.yaml) ----------------------------------------
    mc_roll_p: float = bounded(4.0, 0.0, 12.0, doc="MC_ROLL_P, default 4.0")
    mc_pitch_p: float = bounded(4.0, 0.0, 12.0, doc="MC_PITCH_P, default 4.0")
    mc_yaw_p: float = bounded(2.8, 0.0, 5.0, doc="MC_YAW_P, default 2.8")
    mc_yaw_weight: float = bounded(0.4, 0.0, 1.0, doc="MC_YAW_WEIGHT, default 0.4")
    mc_rollrate_max: float = bounded(220.0, 0.0, 1800.0, unit="deg/s", doc="MC_ROLLRATE_MAX, default 220")
    mc_pitchrate_max: float = bounded(220.0, 0.0, 1800.0, unit="deg/s", doc="MC_PITCHRATE_MAX, default 220")
    mc_yawrate_max: float = bounded(200.0, 0.0, 1800.0, unit="deg/s", doc="MC_YAWRATE_MAX, default 200")
    mc_ref_w_n: float = bounded(50.0, 1.0, 200.0, unit="rad/s",
                                doc="MC_REF_W_N, default 50 rad/s (attitude reference model, PX4 main)")
    mc_ref_ff: float = bounded(0.0, 0.0, 1.0, doc="MC_REF_FF, default 0 (reference-model rate feed-forward gain)")
    mc_ref_ff_max: float = bounded(100.0, 0.0, 1800.0, unit="deg/s", doc="MC_REF_FF_MAX, default 100 (0 = no cap)")

    # --- sensors: vehicle_angular_velocity (imu_gyro_parameters.yaml) -----------------------
    imu_gyro_cutoff: float = bounded(40.0, 0.0, 1000.0, unit="Hz", doc="IMU_GYRO_CUTOFF, default 40 Hz (2nd-order Butterworth)")
    imu_dgyro_cutoff: float = bounded(20.0, 0.0, 1000.0, unit="Hz", doc="IMU_DGYRO_CUTOFF, default 20 Hz (D-term lowpass)")
    imu_gyro_ratemax: int = bounded(400, 100, 2000, unit="Hz", doc="IMU_GYRO_RATEMAX, default 400 (informational: sitl_mock runs the rate loop at its physics rate)")

    # --- control_allocator ------------------------------------------------------------------
    mc_airmode: int = bounded(0, 0, 2, doc="MC_AIRMODE, default 0 (disabled); 1 roll/pitch, 2 roll/pitch/yaw")

    # --- mc_pos_control (multicopter_position_control_*_params.yaml) ------------------------
    mpc_xy_p: float = bounded(0.95, 0.0, 2.0, doc="MPC_XY_P, default 0.95")
    mpc_z_p: float = bounded(1.0, 0.1, 1.5, doc="MPC_Z_P, default 1.0")
    mpc_xy_vel_p_acc: float = bounded(1.8, 1.2, 5.0, doc="MPC_XY_VEL_P_ACC, default 1.8")
    mpc_xy_vel_i_acc: float = bounded(0.4, 0.0, 60.0, doc="MPC_XY_VEL_I_ACC, default 0.4")
    mpc_xy_vel_d_acc: float = bounded(0.2, 0.1, 2.0, doc="MPC_XY_VEL_D_ACC, default 0.2")
    mpc_z_vel_p_acc: float = bounded(4.0, 2.0, 15.0, doc="MPC_Z_VEL_P_ACC, default 4.0")
    mpc_z_vel_i_acc: float = bounded(2.0, 0.2, 3.0, doc="MPC_Z_VEL_I_ACC, default 2.0")
    mpc_z_vel_d_acc: float = bounded(0.0, 0.0, 2.0, doc="MPC_Z_VEL_D_ACC, default 0")
    mpc_xy_vel_max: float = bounded(12.0, 0.0, 20.0, unit="m/s", doc="MPC_XY_VEL_MAX, default 12")
    mpc_z_vel_max_up: float = bounded(3.0, 0.5, 8.0, unit="m/s", doc="MPC_Z_VEL_MAX_UP, default 3")
    mpc_z_vel_max_dn: float = bounded(1.5, 0.5, 4.0, unit="m/s", doc="MPC_Z_VEL_MAX_DN, default 1.5")
    mpc_tiltmax_air: float = bounded(45.0, 20.0, 89.0, unit="deg", doc="MPC_TILTMAX_AIR, default 45")
    mpc_thr_hover: float = bounded(0.5, 0.1, 0.8, doc="MPC_THR_HOVER, default 0.5 (rec. §2: 0.5)")
    mpc_thr_min: float = bounded(0.12, 0.05, 0.5, doc="MPC_THR_MIN, default 0.12")
    mpc_thr_max: float = bounded(1.0, 0.0, 1.0, doc="MPC_THR_MAX, default 1.0")
    mpc_thr_xy_marg: float = bounded(0.3, 0.0, 0.5, doc="MPC_THR_XY_MARG, default 0.3")
    mpc_veld_lp: float = bounded(5.0, 0.0, 50.0, unit="Hz", doc="MPC_VELD_LP, default 5 Hz (velocity-derivative lowpass)")
    mpc_acc_decouple: int = bounded(1, 0, 1, doc="MPC_ACC_DECOUPLE, default 1 (tilt ignores the vertical acceleration)")
    mpc_z_v_auto_up: float = bounded(3.0, 0.5, 8.0, unit="m/s", doc="MPC_Z_V_AUTO_UP, default 3")
    mpc_z_v_auto_dn: float = bounded(1.5, 0.5, 4.0, unit="m/s", doc="MPC_Z_V_AUTO_DN, default 1.5")
    mpc_tko_speed: float = bounded(1.5, 1.0, 5.0, unit="m/s", doc="MPC_TKO_SPEED, default 1.5")
    mpc_tko_ramp_t: float = bounded(3.0, 0.0, 5.0, unit="s", doc="MPC_TKO_RAMP_T, default 3 s")
    mpc_land_speed: float = bounded(0.7, 0.6, _INF, unit="m/s", doc="MPC_LAND_SPEED, default 0.7 (rec. §2: 0.7)")
    mpc_land_crwl: float = bounded(0.3, 0.1, _INF, unit="m/s", doc="MPC_LAND_CRWL, default 0.3")
    mpc_land_alt1: float = bounded(10.0, 0.0, 122.0, unit="m", doc="MPC_LAND_ALT1, default 10")
    mpc_land_alt2: float = bounded(5.0, 0.0, 122.0, unit="m", doc="MPC_LAND_ALT2, default 5")
    mpc_land_alt3: float = bounded(1.0, 0.0, 122.0, unit="m", doc="MPC_LAND_ALT3, default 1")
    mis_takeoff_alt: float = bounded(2.5, 0.0, 80.0, unit="m", doc="MIS_TAKEOFF_ALT, default 2.5 (navigator)")

    # --- commander / navigator (values read back from PX4 SITL, rec. §2) --------------------
    com_of_loss_t: float = bounded(1.0, 0.0, 60.0, unit="s", doc="COM_OF_LOSS_T, default 1.0 (rec. §2)")
    com_obl_rc_act: int = bounded(0, 0, 7, doc="COM_OBL_RC_ACT, default 0 Position (rec. §2)")
    com_fail_act_t: float = bounded(5.0, 0.0, 25.0, unit="s", doc="COM_FAIL_ACT_T, default 5.0 (rec. §2)")
    com_disarm_land: float = bounded(2.0, -1.0, 20.0, unit="s", doc="COM_DISARM_LAND, default 2.0 (rec. §2)")
    com_disarm_prflt: float = bounded(10.0, -1.0, 20.0, unit="s", doc="COM_DISARM_PRFLT, default 10.0 (rec. §2)")
    com_rc_in_mode: int = bounded(1, 0, 4, doc="COM_RC_IN_MODE, 1 in the SIH recording (rec. §2)")
    nav_rcl_act: int = bounded(2, 0, 6, doc="NAV_RCL_ACT, default 2 (rec. §2)")
    nav_dll_act: int = bounded(0, 0, 6, doc="NAV_DLL_ACT, default 0 (rec. §2)")
    com_arm_wo_gps: int = bounded(1, 0, 2, doc="COM_ARM_WO_GPS, default 1 (rec. §2)")

    # --- ekf2: external vision (params_external_vision.yaml) and module.yaml ----------------
    ekf2_ev_ctrl: int = bounded(0, 0, 15, doc="EKF2_EV_CTRL bitmask, default 0 on main: bit0 horizontal position, bit1 vertical "
                                              "position, bit2 3D velocity, bit3 yaw (15 = all)")
    ekf2_hgt_ref: int = bounded(1, 0, 3, doc="EKF2_HGT_REF, default 1: 0 baro, 1 GNSS, 2 range, 3 vision")
    ekf2_ev_delay: float = bounded(0.0, 0.0, 300.0, unit="ms", doc="EKF2_EV_DELAY, default 0 ms (vision delay relative to the IMU)")
    ekf2_ev_noise_md: int = bounded(0, 0, 1, doc="EKF2_EV_NOISE_MD, default 0: message variance, the noise parameters a lower "
                                                 "bound; 1 the noise parameters only")
    ekf2_evp_noise: float = bounded(0.1, 0.01, _INF, unit="m", doc="EKF2_EVP_NOISE, default 0.1 m")
    ekf2_eva_noise: float = bounded(0.1, 0.05, _INF, unit="rad", doc="EKF2_EVA_NOISE, default 0.1 rad on main")
    ekf2_evp_gate: float = bounded(5.0, 1.0, _INF, unit="SD", doc="EKF2_EVP_GATE, default 5 SD")
    ekf2_noaid_tout: int = bounded(5000000, 500000, 10000000, unit="us", doc="EKF2_NOAID_TOUT, default 5 s (max dead-reckoning time)")
    ekf2_acc_noise: float = bounded(0.35, 0.01, 1.0, unit="m/s^2", doc="EKF2_ACC_NOISE, default 0.35 (covariance prediction)")

    # --- read by ``nrd doctor`` (nrd.doctor.checks); PX4 main's parameter reference --------------
    hte_thr_range: float = bounded(0.2, 0.01, 0.4, doc="HTE_THR_RANGE, default 0.2: the hover thrust estimator "
                                                       "(mc_hover_thrust_estimator, always on in PX4 main: no "
                                                       "MPC_USE_HTE) keeps its estimate within MPC_THR_HOVER +- this")
    rc_map_offb_sw: int = bounded(0, 0, 18, doc="RC_MAP_OFFB_SW, default 0 (unassigned): RC channel of the offboard "
                                               "switch (rc_update)")
    ser_tel2_baud: int = bounded(921600, 0, 3000000, unit="baud",
                                 doc="SER_TEL2_BAUD, default 921600 8N1 (TELEM2, the companion port on Pixhawk boards; "
                                     "PX4 serial-port configuration)")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type in ("int", int) and (isinstance(v, bool) or not isinstance(v, int)):
                if isinstance(v, float) and v.is_integer():
                    object.__setattr__(self, f.name, int(v))
                else:
                    raise ConfigError("", f.name, f"{f.name.upper()} is an integer parameter, got {v!r}")
        check_ranges(self)
        if not self.mpc_thr_min < self.mpc_thr_max:
            raise ConfigError("", "mpc_thr_min", f"MPC_THR_MIN ({self.mpc_thr_min}) must be below MPC_THR_MAX ({self.mpc_thr_max})")
        if not self.mpc_thr_min <= self.mpc_thr_hover <= self.mpc_thr_max:
            raise ConfigError(
                "", "mpc_thr_hover",
                f"MPC_THR_HOVER ({self.mpc_thr_hover}) must lie in [MPC_THR_MIN, MPC_THR_MAX] = [{self.mpc_thr_min}, {self.mpc_thr_max}]",
            )
        if not self.mpc_land_alt2 < self.mpc_land_alt1:
            raise ConfigError("", "mpc_land_alt2", f"MPC_LAND_ALT2 ({self.mpc_land_alt2} m) must be below MPC_LAND_ALT1 ({self.mpc_land_alt1} m)")

    # --- PX4 parameter protocol ----------------------------------------------------------------

    def to_param_values(self) -> dict[str, float | int]:
        """PX4 name -> value, in declaration order (for PARAM_VALUE replies and PARAM_REQUEST_LIST)."""
        return {f.name.upper(): getattr(self, f.name) for f in dataclasses.fields(self)}

    @staticmethod
    def param_names() -> tuple[str, ...]:
        """All PX4 names, in declaration order (PARAM_VALUE.param_index is the position)."""
        return tuple(f.name.upper() for f in dataclasses.fields(Px4Params))

    @staticmethod
    def param_type(px4_name: str) -> int:
        """MAV_PARAM_TYPE of a parameter: INT32 (6) for integer parameters, REAL32 (9) otherwise.

        KeyError for a name PX4's store here does not hold (PX4 answers PARAM_ERROR).
        """
        f = _FIELDS[_field_name(px4_name)]
        return MAV_PARAM_TYPE_INT32 if f.type in ("int", int) else MAV_PARAM_TYPE_REAL32

    def with_param(self, px4_name: str, value: float) -> "Px4Params":
        """A copy with one parameter changed (PARAM_SET); ConfigError if unknown or out of range."""
        try:
            key = _field_name(px4_name)
        except KeyError:
            raise ConfigError("", str(px4_name), "unknown PX4 parameter") from None
        f = _FIELDS[key]
        v = value
        if f.type in ("int", int):
            if isinstance(v, float) and not v.is_integer():
                raise ConfigError("", key, f"{key.upper()} is an integer parameter, got {value!r}")
            v = int(v)
        else:
            v = float(v)
        try:
            return dataclasses.replace(self, **{key: v})
        except ConfigError as exc:
            raise ConfigError("", exc.key.split(".")[-1], exc.problem) from None


_FIELDS = {f.name: f for f in dataclasses.fields(Px4Params)}


def _field_name(px4_name: str) -> str:
    key = str(px4_name).strip().lower()
    if key not in _FIELDS:
        raise KeyError(px4_name)
    return key


def load_px4_params(path: str | Path | None = None, *, section: str = "px4", overrides: Mapping | None = None) -> Px4Params:
    """PX4 defaults, then the YAML file's ``section`` (lower-case names), then ``overrides``."""
    params = Px4Params() if path is None else load_yaml(path, Px4Params, section=section)
    if overrides:
        merged = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
        merged.update(overrides)
        params = from_mapping(Px4Params, merged, source="overrides")
    return params
