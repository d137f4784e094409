"""sitl_mock.px4.params: PX4 defaults typed in from PX4's parameter files and the recording.

The expected values below are written out independently of the module: PX4 main's
``*_params.yaml`` defaults (mc_rate_control, mc_att_control, mc_pos_control,
vehicle_angular_velocity) and the parameters the reference recording read back from
PX4 SITL (tests/data/px4_reference/README.md section 2).
"""

from __future__ import annotations

import math

import pytest

from nrd.core.config import ConfigError
from sitl_mock.px4.params import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, Px4Params, load_px4_params

PX4_DEFAULTS = {
    "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_K": 1.0, "MC_RR_INT_LIM": 0.3,
    "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003, "MC_PITCHRATE_K": 1.0, "MC_PR_INT_LIM": 0.3,
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_YAWRATE_K": 1.0, "MC_YR_INT_LIM": 0.3,
    "MC_ROLLRATE_FF": 0.0, "MC_PITCHRATE_FF": 0.0, "MC_YAWRATE_FF": 0.0, "MC_YAW_TQ_CUTOFF": 2.0,
    "MC_ROLL_P": 4.0, "MC_PITCH_P": 4.0, "MC_YAW_P": 2.8, "MC_YAW_WEIGHT": 0.4,
    "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0,
    "IMU_GYRO_CUTOFF": 40.0, "IMU_DGYRO_CUTOFF": 20.0, "MC_AIRMODE": 0,
    "MPC_XY_P": 0.95, "MPC_Z_P": 1.0, "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4, "MPC_XY_VEL_D_ACC": 0.2,
    "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0, "MPC_Z_VEL_D_ACC": 0.0,
    "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5, "MPC_TILTMAX_AIR": 45.0,
    "MPC_THR_MIN": 0.12, "MPC_THR_MAX": 1.0, "MPC_THR_XY_MARG": 0.3, "MPC_TKO_SPEED": 1.5,
    "MPC_LAND_CRWL": 0.3, "MPC_LAND_ALT3": 1.0,
}  # fmt: skip

# README section 2, "Parameters read back"
RECORDED = {
    "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "COM_FAIL_ACT_T": 5.0, "COM_DISARM_LAND": 2.0,
    "COM_DISARM_PRFLT": 10.0, "COM_RC_IN_MODE": 1, "NAV_RCL_ACT": 2, "NAV_DLL_ACT": 0,
    "COM_ARM_WO_GPS": 1, "MPC_LAND_SPEED": 0.7, "MPC_THR_HOVER": 0.5,
}  # fmt: skip


@pytest.mark.parametrize("name, value", sorted({**PX4_DEFAULTS, **RECORDED}.items()))
def test_default_matches_px4(name, value):
    got = Px4Params().to_param_values()[name]
    assert got == value
    assert type(got) is type(value)  # integer parameters stay integers (INT32 on the wire)


def test_names_are_px4_names_and_types():
    values = Px4Params().to_param_values()
    assert list(values) == list(Px4Params.param_names())
    assert all(n == n.upper() and len(n) <= 16 for n in values)  # PARAM_VALUE.param_id is 16 chars
    assert Px4Params.param_type("MC_AIRMODE") == MAV_PARAM_TYPE_INT32
    assert Px4Params.param_type("com_obl_rc_act") == MAV_PARAM_TYPE_INT32
    assert Px4Params.param_type("MC_ROLLRATE_P") == MAV_PARAM_TYPE_REAL32
    with pytest.raises(KeyError):
        Px4Params.param_type("NOT_A_PARAM")


def test_with_param_sets_and_validates():
    p = Px4Params().with_param("MC_ROLLRATE_P", 0.2)
    assert p.mc_rollrate_p == 0.2 and Px4Params().mc_rollrate_p == 0.15
    assert Px4Params().with_param("mc_airmode", 2.0).mc_airmode == 2
    with pytest.raises(ConfigError, match="unknown PX4 parameter"):
        Px4Params().with_param("MC_ROLLRATE_X", 1.0)
    with pytest.raises(ConfigError, match=r"mc_rollrate_p.*out of range.*<= 0\.5"):
        Px4Params().with_param("MC_ROLLRATE_P", 0.9)
    with pytest.raises(ConfigError, match="integer parameter"):
        Px4Params().with_param("MC_AIRMODE", 1.5)


def test_cross_checks():
    with pytest.raises(ConfigError, match="MPC_THR_MIN"):
        Px4Params(mpc_thr_min=0.5, mpc_thr_max=0.4)
    with pytest.raises(ConfigError, match="MPC_THR_HOVER"):
        Px4Params(mpc_thr_hover=0.8, mpc_thr_max=0.7)
    with pytest.raises(ConfigError, match="MPC_LAND_ALT2"):
        Px4Params(mpc_land_alt2=12.0)
    with pytest.raises(ConfigError, match="integer parameter"):
        Px4Params(mc_airmode=0.5)


def test_yaml_section(tmp_path):
    good = tmp_path / "sim.yaml"
    good.write_text("px4:\n  mc_rollrate_p: 0.2\n  mpc_thr_hover: 0.49\n")
    p = load_px4_params(good)
    assert p.mc_rollrate_p == 0.2 and math.isclose(p.mpc_thr_hover, 0.49) and p.mc_yaw_p == 2.8
    assert load_px4_params(good, overrides={"mc_yaw_p": 3.0}).mc_yaw_p == 3.0
    bad_key = tmp_path / "bad_key.yaml"
    bad_key.write_text("px4:\n  mc_rollrate_q: 0.2\n")
    with pytest.raises(ConfigError, match=r"bad_key\.yaml: px4\.mc_rollrate_q: unknown key"):
        load_px4_params(bad_key)
    bad_range = tmp_path / "bad_range.yaml"
    bad_range.write_text("px4:\n  mpc_tiltmax_air: 95\n")
    with pytest.raises(ConfigError, match=r"px4\.mpc_tiltmax_air: 95.0 deg is out of range; allowed: >= 20 and <= 89"):
        load_px4_params(bad_range)
    assert load_px4_params() == Px4Params()
