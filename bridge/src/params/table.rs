//! The vehicle's parameter table: PX4's parameters a client or controller reads, and the
//! simulation's wind and gust settings (`SIM_*`).

use gustpilot_sim::WindConfig;

use super::{ParamDef, ParamValue};

pub(super) fn f(
    name: &'static str,
    value: f32,
    min: f32,
    max: f32,
    description: &'static str,
) -> ParamDef {
    ParamDef {
        name,
        value: ParamValue::F32(value),
        min,
        max,
        description,
    }
}

fn i(name: &'static str, value: i32, min: i32, max: i32, description: &'static str) -> ParamDef {
    ParamDef {
        name,
        value: ParamValue::I32(value),
        min: min as f32,
        max: max as f32,
        description,
    }
}

/// A float parameter from a configuration value, its range widened to include the value (so that
/// any valid simulator configuration fits) and a non-finite value replaced by `fallback`.
fn f_cfg(
    name: &'static str,
    value: f64,
    fallback: f32,
    min: f32,
    max: f32,
    description: &'static str,
) -> ParamDef {
    let v = value as f32;
    let v = if v.is_finite() { v } else { fallback };
    f(name, v, min.min(v), max.max(v), description)
}

/// The vehicle's parameter table, sorted by name: PX4 parameters a client reads or a controller
/// needs (hover thrust, offboard loss handling, mission and landing settings, identity) and the
/// simulation's wind and gust settings taken from `wind` (the random-gust ranges from
/// [`RandomGustConfig::default`](gustpilot_sim::RandomGustConfig::default) when `wind.random_gusts` is `None`).
pub fn vehicle_params(hover_thrust: f32, wind: &WindConfig) -> Vec<ParamDef> {
    let gusts = wind.random_gusts.clone().unwrap_or_default();
    let hover = if hover_thrust.is_finite() {
        hover_thrust
    } else {
        0.5
    };
    let mut defs = vec![
        f(
            "MPC_THR_HOVER",
            hover,
            0.1f32.min(hover),
            0.8f32.max(hover),
            "Hover thrust, fraction of the maximum collective thrust",
        ),
        f(
            "COM_OF_LOSS_T",
            1.0,
            0.0,
            60.0,
            "Offboard setpoint loss timeout, s",
        ),
        i(
            "COM_OBL_RC_ACT",
            0,
            0,
            7,
            "Offboard loss action: 0 position, 1 altitude, 2 manual, 3 return, 4 land, \
             5 hold, 6 terminate, 7 disarm",
        ),
        i(
            "NAV_RCL_ACT",
            2,
            0,
            6,
            "Manual control (RC) loss action: 0 disabled, 1 hold, 2 return, 3 land, 5 terminate, \
             6 disarm",
        ),
        f(
            "COM_DL_LOSS_T",
            10.0,
            5.0,
            300.0,
            "Data link loss timeout: no ground-station HEARTBEAT for this long, s",
        ),
        i(
            "NAV_DLL_ACT",
            0,
            0,
            6,
            "Data link loss action: 0 disabled, 1 hold, 2 return, 3 land, 5 terminate, 6 disarm",
        ),
        i(
            "COM_RCL_EXCEPT",
            0,
            0,
            7,
            "Modes without the RC-loss failsafe, bits: 0 mission, 1 hold, 2 offboard (here the \
             RC-loss failsafe runs only in the stick modes, which no bit excepts)",
        ),
        f(
            "MIS_TAKEOFF_ALT",
            2.5,
            0.0,
            100.0,
            "Takeoff altitude above home, m",
        ),
        f(
            "MPC_LAND_SPEED",
            0.7,
            0.1,
            5.0,
            "Landing descent speed, m/s",
        ),
        f(
            "MPC_LAND_ALT1",
            10.0,
            0.0,
            122.0,
            "Landing: above this height over home descend at MPC_Z_V_AUTO_DN, m",
        ),
        f(
            "MPC_LAND_ALT2",
            5.0,
            0.0,
            122.0,
            "Landing: below this height over home descend at MPC_LAND_SPEED, m",
        ),
        f(
            "MPC_Z_V_AUTO_DN",
            1.5,
            0.5,
            4.0,
            "Automatic descent speed, m/s",
        ),
        f(
            "MPC_VEL_MANUAL",
            10.0,
            0.5,
            20.0,
            "Maximum horizontal speed in POSCTL, m/s (at most MPC_XY_VEL_MAX)",
        ),
        f(
            "MPC_XY_VEL_MAX",
            5.0,
            0.0,
            20.0,
            "Maximum horizontal speed, m/s",
        ),
        f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "Maximum climb rate, m/s"),
        f(
            "NAV_ACC_RAD",
            2.0,
            0.05,
            200.0,
            "Waypoint acceptance radius, m",
        ),
        f(
            "RTL_RETURN_ALT",
            10.0,
            0.0,
            150.0,
            "Return altitude above home, m",
        ),
        f(
            "COM_DISARM_LAND",
            2.0,
            -1.0,
            20.0,
            "Disarm delay after landing, s (-1: never)",
        ),
        i(
            "GF_ACTION",
            2,
            0,
            5,
            "Geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land",
        ),
        i("MAV_SYS_ID", 1, 1, 250, "MAVLink system id"),
        i(
            "MAV_TYPE",
            13,
            0,
            50,
            "MAVLink vehicle type (13: hexarotor)",
        ),
        i(
            "SYS_FAILURE_EN",
            0,
            0,
            1,
            "Failure injection (MAV_CMD_INJECT_FAILURE): 0 disabled (the command is denied), 1 enabled",
        ),
        f(
            "SIM_MOT_SLOW_EFF",
            0.5,
            0.0,
            1.0,
            "Sim: thrust fraction a motor keeps after FAILURE_TYPE_SLOW is injected",
        ),
        i(
            "SYS_AUTOSTART",
            6001,
            0,
            9_999_999,
            "Airframe (6001: generic hexarotor x)",
        ),
        i(
            "SIM_WIND_FIELD",
            i32::from(wind.field.is_some()),
            0,
            1,
            "Sim: custom static wind field on (hemicyl unless a file is configured)",
        ),
        f_cfg(
            "SIM_WIND_SPD",
            wind.wind_speed_mean_m_s,
            0.0,
            0.0,
            50.0,
            "Sim: mean wind speed, m/s",
        ),
        f_cfg(
            "SIM_WIND_FORCE",
            wind.wind_force_mean_n,
            0.0,
            -50.0,
            50.0,
            "Sim: constant wind force, N",
        ),
        i(
            "SIM_GUST_ENABLE",
            i32::from(wind.random_gusts.is_some()),
            0,
            1,
            "Sim: random gusts on",
        ),
        f_cfg(
            "SIM_GUST_F_MIN",
            gusts.force_n[0],
            1.0,
            0.0,
            50.0,
            "Sim: gust force, lower bound, N",
        ),
        f_cfg(
            "SIM_GUST_F_MAX",
            gusts.force_n[1],
            4.0,
            0.0,
            50.0,
            "Sim: gust force, upper bound, N",
        ),
        f_cfg(
            "SIM_GUST_D_MIN",
            gusts.duration_s[0],
            0.5,
            0.01,
            60.0,
            "Sim: gust duration, lower bound, s",
        ),
        f_cfg(
            "SIM_GUST_D_MAX",
            gusts.duration_s[1],
            3.0,
            0.01,
            60.0,
            "Sim: gust duration, upper bound, s",
        ),
        f_cfg(
            "SIM_GUST_GAP_MIN",
            gusts.gap_s[0],
            2.0,
            0.0,
            600.0,
            "Sim: calm between gusts, lower bound, s",
        ),
        f_cfg(
            "SIM_GUST_GAP_MAX",
            gusts.gap_s[1],
            10.0,
            0.0,
            600.0,
            "Sim: calm between gusts, upper bound, s",
        ),
        f_cfg(
            "SIM_GUST_T0_MIN",
            gusts.first_start_s[0],
            1.0,
            0.0,
            600.0,
            "Sim: first gust start after reset, lower bound, s",
        ),
        f_cfg(
            "SIM_GUST_T0_MAX",
            gusts.first_start_s[1],
            10.0,
            0.0,
            600.0,
            "Sim: first gust start after reset, upper bound, s",
        ),
    ];
    defs.extend(battery_params());
    defs.sort_by(|a, b| a.name.cmp(b.name));
    defs
}

/// The batteries' parameters (PX4's names; `crate::battery` reads them).
fn battery_params() -> Vec<ParamDef> {
    vec![
        i(
            "BAT1_SOURCE",
            0,
            -1,
            2,
            "Battery 1 source: -1 disabled, 0 power module, 1 external, 2 ESCs",
        ),
        i("BAT1_N_CELLS", 4, 1, 14, "Battery 1: cells in series"),
        f(
            "BAT1_V_EMPTY",
            3.5,
            2.5,
            4.5,
            "Battery 1: empty cell voltage, V",
        ),
        f(
            "BAT1_V_CHARGED",
            4.2,
            3.0,
            5.0,
            "Battery 1: full cell voltage, V",
        ),
        f(
            "BAT1_CAPACITY",
            5000.0,
            1.0,
            100_000.0,
            "Battery 1: capacity, mAh",
        ),
        i(
            "BAT2_SOURCE",
            -1,
            -1,
            2,
            "Battery 2 source: -1 disabled, 0 power module, 1 external, 2 ESCs",
        ),
        i("BAT2_N_CELLS", 4, 1, 14, "Battery 2: cells in series"),
        f(
            "BAT2_V_EMPTY",
            3.5,
            2.5,
            4.5,
            "Battery 2: empty cell voltage, V",
        ),
        f(
            "BAT2_V_CHARGED",
            4.2,
            3.0,
            5.0,
            "Battery 2: full cell voltage, V",
        ),
        f(
            "BAT2_CAPACITY",
            5000.0,
            1.0,
            100_000.0,
            "Battery 2: capacity, mAh",
        ),
        f(
            "SIM_BAT_MIN_PCT",
            50.0,
            0.0,
            100.0,
            "Sim: the batteries drain no lower than this, %",
        ),
    ]
}
