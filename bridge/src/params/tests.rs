//! The params module's tests.

use super::table::f;
use super::*;
use gustpilot_sim::GustShape;
use mavlink::dialects::common::{PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA};

fn wind() -> WindConfig {
    WindConfig {
        field: Some(FieldSource::Hemicyl),
        wind_speed_mean_m_s: 3.0,
        random_gusts: Some(RandomGustConfig {
            azimuth_deg: [10.0, 20.0],
            shape: GustShape::OneMinusCosine,
            ..RandomGustConfig::default()
        }),
        ..WindConfig::default()
    }
}

fn params() -> Params {
    Params::try_new(vehicle_params(0.42, &wind())).expect("valid table")
}

fn values(out: &ParamOutcome) -> Vec<PARAM_VALUE_DATA> {
    out.replies
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(v) => Some(v.clone()),
            _ => None,
        })
        .collect()
}

fn texts(out: &ParamOutcome) -> Vec<(MavSeverity, String)> {
    out.replies
        .iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => {
                Some((t.severity, t.text.to_str().unwrap_or("").to_owned()))
            }
            _ => None,
        })
        .collect()
}

fn list(ts: u8, tc: u8) -> MavMessage {
    MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: ts,
        target_component: tc,
    })
}

fn read_name(name: &str) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: encode_param_id(name),
    })
}

fn read_index(k: i16) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: k,
        target_system: 1,
        target_component: 0,
        param_id: encode_param_id(""),
    })
}

fn set_msg(name: &str, value: f32, ty: MavParamType) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: encode_param_id(name),
        param_type: ty,
    })
}

fn set_f32(name: &str, v: f32) -> MavMessage {
    set_msg(name, v, MavParamType::MAV_PARAM_TYPE_REAL32)
}

fn set_i32(name: &str, v: i32) -> MavMessage {
    set_msg(
        name,
        f32::from_bits(v as u32),
        MavParamType::MAV_PARAM_TYPE_INT32,
    )
}

#[test]
fn table_has_the_required_params_with_their_types_and_defaults() {
    let p = params();
    assert_eq!(p.get("MPC_THR_HOVER"), Some(ParamValue::F32(0.42)));
    assert_eq!(p.get("COM_OF_LOSS_T"), Some(ParamValue::F32(1.0)));
    assert_eq!(p.get("COM_OBL_RC_ACT"), Some(ParamValue::I32(0)));
    assert_eq!(
        p.get("GF_ACTION"),
        Some(ParamValue::I32(2)),
        "PX4's default: hold"
    );
    assert_eq!(p.get("MIS_TAKEOFF_ALT"), Some(ParamValue::F32(2.5)));
    assert_eq!(p.get("MPC_LAND_SPEED"), Some(ParamValue::F32(0.7)));
    assert_eq!(p.get("MPC_XY_VEL_MAX"), Some(ParamValue::F32(5.0)));
    assert_eq!(p.get("MPC_Z_VEL_MAX_UP"), Some(ParamValue::F32(3.0)));
    assert_eq!(p.get("NAV_ACC_RAD"), Some(ParamValue::F32(2.0)));
    assert_eq!(p.get("RTL_RETURN_ALT"), Some(ParamValue::F32(10.0)));
    assert_eq!(p.get("COM_DISARM_LAND"), Some(ParamValue::F32(2.0)));
    assert_eq!(p.get("MAV_SYS_ID"), Some(ParamValue::I32(1)));
    assert_eq!(p.get("MAV_TYPE"), Some(ParamValue::I32(13)));
    assert_eq!(p.get("SYS_AUTOSTART"), Some(ParamValue::I32(6001)));
    assert_eq!(p.get("SIM_WIND_FIELD"), Some(ParamValue::I32(1)));
    assert_eq!(p.get("SIM_WIND_SPD"), Some(ParamValue::F32(3.0)));
    assert_eq!(p.get("SIM_WIND_FORCE"), Some(ParamValue::F32(0.0)));
    assert_eq!(p.get("SIM_GUST_ENABLE"), Some(ParamValue::I32(1)));
    let g = RandomGustConfig::default();
    assert_eq!(p.get_f32("SIM_GUST_F_MIN"), Some(g.force_n[0] as f32));
    assert_eq!(p.get_f32("SIM_GUST_F_MAX"), Some(g.force_n[1] as f32));
    assert_eq!(p.get_f32("SIM_GUST_D_MIN"), Some(g.duration_s[0] as f32));
    assert_eq!(p.get_f32("SIM_GUST_D_MAX"), Some(g.duration_s[1] as f32));
    assert_eq!(p.get_f32("SIM_GUST_GAP_MIN"), Some(g.gap_s[0] as f32));
    assert_eq!(p.get_f32("SIM_GUST_GAP_MAX"), Some(g.gap_s[1] as f32));
    assert_eq!(
        p.get_f32("SIM_GUST_T0_MIN"),
        Some(g.first_start_s[0] as f32)
    );
    assert_eq!(
        p.get_f32("SIM_GUST_T0_MAX"),
        Some(g.first_start_s[1] as f32)
    );
    assert_eq!(p.get_i32("COM_OBL_RC_ACT"), Some(0));
    assert_eq!(p.get_i32("MPC_THR_HOVER"), None);
    assert_eq!(p.get_f32("SYS_AUTOSTART"), Some(6001.0));
    assert_eq!(p.get("NO_SUCH"), None);
}

#[test]
fn names_fit_in_16_bytes_are_unique_and_sorted() {
    let defs = vehicle_params(0.42, &WindConfig::default());
    for d in &defs {
        assert!(
            !d.name.is_empty() && d.name.len() <= MAX_NAME_LEN,
            "{}",
            d.name
        );
        assert!(!d.description.is_empty());
    }
    assert!(defs.windows(2).all(|w| w[0].name < w[1].name));
    assert!(Params::try_new(defs).is_ok());
}

#[test]
fn without_wind_the_sim_flags_are_off_and_gust_ranges_default() {
    let p = Params::new(vehicle_params(0.42, &WindConfig::default()));
    assert_eq!(p.get_i32("SIM_WIND_FIELD"), Some(0));
    assert_eq!(p.get_i32("SIM_GUST_ENABLE"), Some(0));
    assert_eq!(p.get_f32("SIM_GUST_F_MAX"), Some(4.0));
}

#[test]
fn try_new_rejects_bad_tables() {
    let mut defs = vehicle_params(0.42, &WindConfig::default());
    defs.push(defs[0].clone());
    assert!(matches!(
        Params::try_new(defs),
        Err(ParamError::InvalidDef { .. })
    ));
    let long = vec![f("ABCDEFGHIJKLMNOPQ", 1.0, 0.0, 2.0, "17 chars")];
    assert!(Params::try_new(long).is_err());
    let outside = vec![f("X", 3.0, 0.0, 2.0, "value above max")];
    assert!(Params::try_new(outside).is_err());
}

#[test]
fn list_returns_every_param_once_with_indices_and_count() {
    let mut p = params();
    let out = p.handle(&list(1, 1));
    assert_eq!(out.changed, None);
    let v = values(&out);
    assert_eq!(v.len(), p.len());
    for (k, pv) in v.iter().enumerate() {
        assert_eq!(pv.param_index as usize, k);
        assert_eq!(pv.param_count as usize, p.len());
        let name = decode_param_id(&pv.param_id).expect("utf-8");
        assert_eq!(name, p.defs()[k].name);
        assert_eq!(pv.param_type, p.defs()[k].value.mav_type());
    }
    // Broadcast addressing is answered too.
    assert_eq!(values(&p.handle(&list(0, 0))).len(), p.len());
}

#[test]
fn int_params_travel_bytewise() {
    let mut p = params();
    let out = p.handle(&read_name("SYS_AUTOSTART"));
    let v = &values(&out)[0];
    assert_eq!(v.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(v.param_value.to_bits(), 6001);
    assert_ne!(v.param_value, 6001.0);
    let out = p.handle(&read_name("MPC_THR_HOVER"));
    let v = &values(&out)[0];
    assert_eq!(v.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
    assert_eq!(v.param_value, 0.42);
}

#[test]
fn read_by_name_and_by_index() {
    let mut p = params();
    let k = p.index_of("NAV_ACC_RAD").expect("present");
    let by_name = values(&p.handle(&read_name("NAV_ACC_RAD")));
    assert_eq!(by_name.len(), 1);
    assert_eq!(by_name[0].param_index as usize, k);
    assert_eq!(by_name[0].param_count as usize, p.len());
    assert_eq!(by_name[0].param_value, 2.0);

    let by_index = values(&p.handle(&read_index(k as i16)));
    assert_eq!(by_index, by_name);
    let last = p.len() - 1;
    let v = values(&p.handle(&read_index(last as i16)));
    assert_eq!(v[0].param_index as usize, last);
    assert_eq!(decode_param_id(&v[0].param_id), Some(p.defs()[last].name));
}

#[test]
fn read_of_unknown_name_or_index_gives_statustext_only() {
    let mut p = params();
    let out = p.handle(&read_name("NOPE"));
    assert!(values(&out).is_empty());
    assert_eq!(texts(&out).len(), 1);
    let out = p.handle(&read_index(p.len() as i16));
    assert!(values(&out).is_empty());
    assert_eq!(texts(&out).len(), 1);
}

#[test]
fn set_float_round_trips_and_echoes() {
    let mut p = params();
    let out = p.handle(&set_f32("MPC_THR_HOVER", 0.5));
    assert_eq!(out.changed, Some("MPC_THR_HOVER"));
    let v = values(&out);
    assert_eq!(v.len(), 1);
    assert_eq!(v[0].param_value, 0.5);
    assert_eq!(
        v[0].param_index as usize,
        p.index_of("MPC_THR_HOVER").unwrap_or(999)
    );
    assert_eq!(v[0].param_count as usize, p.len());
    assert!(texts(&out).is_empty());
    assert_eq!(p.get_f32("MPC_THR_HOVER"), Some(0.5));
    let read = values(&p.handle(&read_name("MPC_THR_HOVER")));
    assert_eq!(read[0].param_value, 0.5);
}

#[test]
fn set_int_bytewise_round_trips() {
    let mut p = params();
    let out = p.handle(&set_i32("COM_OBL_RC_ACT", 4));
    assert_eq!(out.changed, Some("COM_OBL_RC_ACT"));
    let v = values(&out);
    assert_eq!(v[0].param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(v[0].param_value.to_bits() as i32, 4);
    assert_eq!(p.get_i32("COM_OBL_RC_ACT"), Some(4));
    // A large integer whose bit pattern is a NaN as f32 is still a valid INT32.
    let out = p.handle(&set_i32("SYS_AUTOSTART", 4001));
    assert_eq!(out.changed, Some("SYS_AUTOSTART"));
    assert_eq!(p.get_i32("SYS_AUTOSTART"), Some(4001));
}

#[test]
fn out_of_range_set_is_refused_and_echoes_the_old_value() {
    let mut p = params();
    let out = p.handle(&set_f32("MPC_THR_HOVER", 0.95));
    assert_eq!(out.changed, None);
    let v = values(&out);
    assert_eq!(v.len(), 1);
    assert_eq!(v[0].param_value, 0.42);
    let t = texts(&out);
    assert_eq!(t.len(), 1);
    assert_eq!(t[0].0, MavSeverity::MAV_SEVERITY_WARNING);
    assert!(t[0].1.contains("out of range"), "{}", t[0].1);
    assert_eq!(p.get_f32("MPC_THR_HOVER"), Some(0.42));

    let out = p.handle(&set_i32("COM_OBL_RC_ACT", 8));
    assert_eq!(out.changed, None);
    assert_eq!(values(&out)[0].param_value.to_bits(), 0);
    assert_eq!(p.get_i32("COM_OBL_RC_ACT"), Some(0));
}

#[test]
fn wrong_type_and_non_finite_sets_are_refused() {
    let mut p = params();
    // 4.0 as REAL32 for an INT32 parameter (what pymavlink's default param_set_send sends).
    let out = p.handle(&set_f32("COM_OBL_RC_ACT", 4.0));
    assert_eq!(out.changed, None);
    assert!(
        texts(&out)[0].1.contains("type mismatch"),
        "{:?}",
        texts(&out)
    );
    assert_eq!(p.get_i32("COM_OBL_RC_ACT"), Some(0));
    // INT32 for a float parameter.
    let out = p.handle(&set_i32("NAV_ACC_RAD", 3));
    assert_eq!(out.changed, None);
    assert_eq!(values(&out)[0].param_value, 2.0);
    // An unsupported MAVLink type.
    let out = p.handle(&set_msg(
        "NAV_ACC_RAD",
        3.0,
        MavParamType::MAV_PARAM_TYPE_UINT8,
    ));
    assert_eq!(out.changed, None);
    assert_eq!(p.get_f32("NAV_ACC_RAD"), Some(2.0));
    // NaN and infinity.
    for bad in [f32::NAN, f32::INFINITY] {
        let out = p.handle(&set_f32("NAV_ACC_RAD", bad));
        assert_eq!(out.changed, None);
        assert!(texts(&out)[0].1.contains("not finite"));
        assert_eq!(p.get_f32("NAV_ACC_RAD"), Some(2.0));
    }
    assert_eq!(
        p.set("NAV_ACC_RAD", ParamValue::I32(3)),
        Err(ParamError::TypeMismatch {
            name: "NAV_ACC_RAD",
            expected: MavParamType::MAV_PARAM_TYPE_REAL32,
            got: MavParamType::MAV_PARAM_TYPE_INT32,
        })
    );
}

#[test]
fn unknown_name_gets_statustext_only() {
    let mut p = params();
    let before = p.clone();
    let out = p.handle(&set_f32("NO_SUCH_PARAM", 1.0));
    assert_eq!(out.changed, None);
    assert!(values(&out).is_empty());
    let t = texts(&out);
    assert_eq!(t.len(), 1);
    assert!(t[0].1.contains("NO_SUCH_PARAM"));
    assert_eq!(p, before);
    assert_eq!(
        p.set("NO_SUCH_PARAM", ParamValue::F32(1.0)),
        Err(ParamError::Unknown("NO_SUCH_PARAM".into()))
    );
}

#[test]
fn sixteen_char_name_without_nul_is_decoded() {
    let mut defs = vehicle_params(0.42, &WindConfig::default());
    defs.push(f("ABCDEFGHIJKLMNOP", 1.0, 0.0, 2.0, "16 chars"));
    let mut p = Params::try_new(defs).expect("valid");
    let out = p.handle(&set_f32("ABCDEFGHIJKLMNOP", 1.5));
    assert_eq!(out.changed, Some("ABCDEFGHIJKLMNOP"));
    let v = values(&out);
    let raw: &[u8; 16] = &v[0].param_id;
    assert_eq!(raw, b"ABCDEFGHIJKLMNOP");
}

#[test]
fn messages_for_other_systems_or_components_are_ignored() {
    let mut p = params();
    assert_eq!(p.handle(&list(7, 1)), ParamOutcome::default());
    assert_eq!(p.handle(&list(1, 190)), ParamOutcome::default());
    let msg = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 0.5,
        target_system: 7,
        target_component: 1,
        param_id: encode_param_id("MPC_THR_HOVER"),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    assert_eq!(p.handle(&msg), ParamOutcome::default());
    assert_eq!(p.get_f32("MPC_THR_HOVER"), Some(0.42));
    // Other message types.
    let other = statustext(MavSeverity::MAV_SEVERITY_INFO, "hi");
    assert_eq!(p.handle(&other), ParamOutcome::default());
}

#[test]
fn gust_range_order_is_enforced() {
    let mut p = params();
    let err = p.set("SIM_GUST_F_MIN", ParamValue::F32(5.0));
    assert!(matches!(err, Err(ParamError::RangeOrder { .. })), "{err:?}");
    let err = p.set("SIM_GUST_D_MAX", ParamValue::F32(0.1));
    assert!(matches!(err, Err(ParamError::RangeOrder { .. })), "{err:?}");
    p.set("SIM_GUST_F_MAX", ParamValue::F32(8.0))
        .expect("raise max first");
    p.set("SIM_GUST_F_MIN", ParamValue::F32(5.0))
        .expect("then min");
}

#[test]
fn apply_wind_writes_changes_back_and_keeps_the_rest() {
    let mut p = params();
    let mut w = wind();
    let out = p.handle(&set_f32("SIM_GUST_F_MAX", 6.5));
    assert_eq!(out.changed, Some("SIM_GUST_F_MAX"));
    p.set("SIM_WIND_SPD", ParamValue::F32(4.5))
        .expect("in range");
    p.apply_wind(&mut w);
    let g = w.random_gusts.as_ref().expect("gusts kept");
    assert_eq!(g.force_n[1], 6.5);
    assert_eq!(g.force_n[0], 1.0);
    assert_eq!(g.azimuth_deg, [10.0, 20.0]);
    assert_eq!(g.shape, GustShape::OneMinusCosine);
    assert_eq!(w.wind_speed_mean_m_s, 4.5);
    assert_eq!(w.field, Some(FieldSource::Hemicyl));
    assert!(w.validate().is_ok());
}

#[test]
fn apply_wind_of_an_unchanged_table_is_the_identity() {
    let mut w = wind();
    if let Some(g) = w.random_gusts.as_mut() {
        g.force_n = [0.3, 2.7]; // not exact in f32
        g.first_start_s = [0.1, 9.9];
    }
    w.field = Some(FieldSource::File("custom.txt".into()));
    let p = Params::try_new(vehicle_params(0.42, &w)).expect("valid");
    let mut applied = w.clone();
    p.apply_wind(&mut applied);
    assert_eq!(applied, w);
}

#[test]
fn apply_wind_switches_field_and_gusts() {
    let mut p = Params::new(vehicle_params(0.42, &WindConfig::default()));
    let mut w = WindConfig::default();
    p.set("SIM_WIND_FIELD", ParamValue::I32(1)).expect("ok");
    p.set("SIM_GUST_ENABLE", ParamValue::I32(1)).expect("ok");
    p.set("SIM_GUST_T0_MAX", ParamValue::F32(20.0)).expect("ok");
    p.apply_wind(&mut w);
    assert_eq!(w.field, Some(FieldSource::Hemicyl));
    let g = w.random_gusts.clone().expect("gusts on");
    assert_eq!(g.first_start_s, [1.0, 20.0]);
    assert_eq!(g.azimuth_deg, RandomGustConfig::default().azimuth_deg);

    p.set("SIM_WIND_FIELD", ParamValue::I32(0)).expect("ok");
    p.set("SIM_GUST_ENABLE", ParamValue::I32(0)).expect("ok");
    p.apply_wind(&mut w);
    assert_eq!(w.field, None);
    assert_eq!(w.random_gusts, None);
}

proptest::proptest! {
    /// Whatever PARAM_SET arrives, every parameter stays of its type and in its range, the
    /// reply echoes the stored value, and `changed` is set exactly when the value was taken.
    #[test]
    fn any_param_set_keeps_the_table_valid(
        k in 0usize..64,
        bits in proptest::num::u32::ANY,
        int_type in proptest::bool::ANY,
        in_range_value in proptest::bool::ANY,
        frac in 0.0f32..=1.0,
    ) {
        let mut p = params();
        let def = p.defs()[k % p.len()].clone();
        let name = def.name;
        // Half the cases: a value of the right type inside the range; else any bits, any type.
        let (bits, ty) = if in_range_value {
            let v = def.min + frac * (def.max - def.min);
            match def.value {
                ParamValue::I32(_) => {
                    (v.round() as i32 as u32, MavParamType::MAV_PARAM_TYPE_INT32)
                }
                ParamValue::F32(_) => {
                    (v.min(def.max).to_bits(), MavParamType::MAV_PARAM_TYPE_REAL32)
                }
            }
        } else if int_type {
            (bits, MavParamType::MAV_PARAM_TYPE_INT32)
        } else {
            (bits, MavParamType::MAV_PARAM_TYPE_REAL32)
        };
        let out = p.handle(&set_msg(name, f32::from_bits(bits), ty));
        let echo = values(&out);
        proptest::prop_assert_eq!(echo.len(), 1);
        let stored = p.get(name).expect("known");
        proptest::prop_assert_eq!(echo[0].param_value.to_bits(), stored.to_wire().to_bits());
        let order_pair = RANGE_PAIRS.iter().any(|(a, b)| *a == name || *b == name);
        if in_range_value && !order_pair {
            proptest::prop_assert_eq!(out.changed, Some(name));
        }
        if out.changed.is_some() {
            let sent = ParamValue::from_wire(f32::from_bits(bits), ty).expect("int or float");
            proptest::prop_assert_eq!(stored.to_wire().to_bits(), sent.to_wire().to_bits());
        } else {
            proptest::prop_assert_eq!(texts(&out).len(), 1);
        }
        proptest::prop_assert!(Params::try_new(p.defs().to_vec()).is_ok());
    }
}

#[test]
fn statustext_is_cut_to_50_bytes_at_a_char_boundary() {
    let long = format!("{}é", "x".repeat(49));
    let MavMessage::STATUSTEXT(t) = statustext(MavSeverity::MAV_SEVERITY_WARNING, &long) else {
        panic!("not a STATUSTEXT");
    };
    assert_eq!(t.text.to_str().ok(), Some("x".repeat(49).as_str()));
    assert_eq!(t.severity, MavSeverity::MAV_SEVERITY_WARNING);
}
