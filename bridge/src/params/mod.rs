//! The parameter microservice, PX4 flavour: a fixed table of named `INT32` and `FLOAT`
//! parameters served over PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, each answered
//! with PARAM_VALUE.
//!
//! Like PX4 (which announces `MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`), an `INT32` parameter
//! travels in PARAM_VALUE's `f32` field as the bit pattern of the integer, and a PARAM_SET of type
//! `INT32` is decoded the same way. The table also carries the simulation's wind and gust settings
//! (`SIM_*`), which [`Params::apply_wind`] writes back into a [`WindConfig`] for the next episode.
//!
//! The table itself (names, defaults, ranges, descriptions) is [`vehicle_params`], in `table`; this
//! module is the store and the protocol. [`Params::handle`] is pure: it takes one received message and returns the replies to send
//! (on the link it came from; PX4 also broadcasts a changed value on every link) and the name of
//! the parameter a PARAM_SET changed, if any.

use gustpilot_sim::{FieldSource, RandomGustConfig, WindConfig};
use mavlink::dialects::common::{
    MavMessage, MavParamType, MavSeverity, PARAM_SET_DATA, PARAM_VALUE_DATA, STATUSTEXT_DATA,
};
use mavlink::types::CharArray;

mod table;

pub use table::vehicle_params;

/// The vehicle's default MAVLink system id (PX4 SITL instance 0; instance N is N + 1).
pub const VEHICLE_SYSTEM_ID: u8 = 1;
/// The vehicle's MAVLink component id (`MAV_COMP_ID_AUTOPILOT1`).
pub const VEHICLE_COMPONENT_ID: u8 = 1;
/// The longest parameter name MAVLink carries (`param_id` is 16 bytes, NUL-padded when shorter).
pub const MAX_NAME_LEN: usize = 16;
/// STATUSTEXT's text length in bytes.
pub const STATUSTEXT_LEN: usize = 50;

/// Whether a message with these target fields is meant for the vehicle: system 1 or broadcast (0),
/// component 1 or broadcast (0). pymavlink addresses most requests to component 0.
pub fn addressed_to_vehicle(target_system: u8, target_component: u8) -> bool {
    addressed_to(VEHICLE_SYSTEM_ID, target_system, target_component)
}

/// Whether a message with these target fields is meant for the autopilot with system id `system_id`
/// (component 1; 0 is broadcast for either).
pub fn addressed_to(system_id: u8, target_system: u8, target_component: u8) -> bool {
    (target_system == 0 || target_system == system_id)
        && (target_component == 0 || target_component == VEHICLE_COMPONENT_ID)
}

/// A STATUSTEXT with `text` cut to 50 bytes (at a character boundary) and NUL-padded.
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let mut end = text.len().min(STATUSTEXT_LEN);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let mut bytes = [0u8; STATUSTEXT_LEN];
    bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: CharArray::new(bytes),
        id: 0,
        chunk_seq: 0,
    })
}

/// A parameter name as MAVLink's 16-byte `param_id`: the bytes of `name`, NUL-padded (cut at 16).
pub fn encode_param_id(name: &str) -> CharArray<MAX_NAME_LEN> {
    let mut bytes = [0u8; MAX_NAME_LEN];
    let n = name.len().min(MAX_NAME_LEN);
    bytes[..n].copy_from_slice(&name.as_bytes()[..n]);
    CharArray::new(bytes)
}

/// The name in a received 16-byte `param_id`: the bytes up to the first NUL (all 16 when there is
/// none). `None` when they are not UTF-8.
pub fn decode_param_id(id: &CharArray<MAX_NAME_LEN>) -> Option<&str> {
    let bytes: &[u8; MAX_NAME_LEN] = id;
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(MAX_NAME_LEN);
    std::str::from_utf8(&bytes[..end]).ok()
}

/// A parameter's value: PX4 parameters are 32-bit integers or 32-bit floats.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// `MAV_PARAM_TYPE_INT32`.
    I32(i32),
    /// `MAV_PARAM_TYPE_REAL32`.
    F32(f32),
}

impl ParamValue {
    /// The MAVLink type of this value.
    pub fn mav_type(&self) -> MavParamType {
        match self {
            ParamValue::I32(_) => MavParamType::MAV_PARAM_TYPE_INT32,
            ParamValue::F32(_) => MavParamType::MAV_PARAM_TYPE_REAL32,
        }
    }

    /// The value as an `f32` number (integers converted, not bit-cast).
    pub fn as_f32(&self) -> f32 {
        match *self {
            ParamValue::I32(v) => v as f32,
            ParamValue::F32(v) => v,
        }
    }

    /// The `param_value` field that carries this value, bytewise encoded: an integer's bit pattern
    /// reinterpreted as `f32`, a float as itself.
    pub fn to_wire(&self) -> f32 {
        match *self {
            ParamValue::I32(v) => f32::from_bits(v as u32),
            ParamValue::F32(v) => v,
        }
    }

    /// Decodes a bytewise-encoded `param_value` of the given type. Only `INT32` and `REAL32` exist
    /// on this vehicle (as on PX4).
    pub fn from_wire(value: f32, param_type: MavParamType) -> Result<Self, ParamError> {
        match param_type {
            MavParamType::MAV_PARAM_TYPE_INT32 => Ok(ParamValue::I32(value.to_bits() as i32)),
            MavParamType::MAV_PARAM_TYPE_REAL32 => Ok(ParamValue::F32(value)),
            other => Err(ParamError::UnsupportedType(other)),
        }
    }

    fn same_type(&self, other: &ParamValue) -> bool {
        matches!(
            (self, other),
            (ParamValue::I32(_), ParamValue::I32(_)) | (ParamValue::F32(_), ParamValue::F32(_))
        )
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::I32(v) => write!(f, "{v}"),
            ParamValue::F32(v) => write!(f, "{v}"),
        }
    }
}

/// A parameter's definition and current value.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDef {
    /// Name, at most 16 ASCII characters.
    pub name: &'static str,
    /// Current value; its variant is the parameter's type.
    pub value: ParamValue,
    /// Smallest accepted value (integers compared exactly).
    pub min: f32,
    /// Largest accepted value.
    pub max: f32,
    /// One-line description with the unit.
    pub description: &'static str,
}

/// Why a parameter could not be set (or a table not built).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// No parameter has this name.
    #[error("unknown param: {0}")]
    Unknown(String),
    /// The value's type is not the parameter's.
    #[error("{name}: type mismatch, expected {expected:?}")]
    TypeMismatch {
        /// Parameter name.
        name: &'static str,
        /// The parameter's type.
        expected: MavParamType,
        /// The type that was sent.
        got: MavParamType,
    },
    /// The MAVLink type is not one this vehicle uses (only INT32 and REAL32).
    #[error("unsupported param type {0:?}")]
    UnsupportedType(MavParamType),
    /// A float value is NaN or infinite.
    #[error("{name}: value not finite")]
    NotFinite {
        /// Parameter name.
        name: &'static str,
    },
    /// The value is outside the parameter's range.
    #[error("{name}: {value} out of range [{min}, {max}]")]
    OutOfRange {
        /// Parameter name.
        name: &'static str,
        /// The refused value.
        value: ParamValue,
        /// Smallest accepted value.
        min: f32,
        /// Largest accepted value.
        max: f32,
    },
    /// The value would put a `*_MIN` parameter above its `*_MAX` partner (or the reverse); set the
    /// other end of the range first.
    #[error("{name}: {value} would make {min_name} > {max_name}")]
    RangeOrder {
        /// Parameter name.
        name: &'static str,
        /// The refused value.
        value: ParamValue,
        /// The `*_MIN` parameter of the pair.
        min_name: &'static str,
        /// The `*_MAX` parameter of the pair.
        max_name: &'static str,
    },
    /// A table entry is unusable: bad name, duplicate name, bad range, or value out of range.
    #[error("invalid param table entry {name}: {reason}")]
    InvalidDef {
        /// Parameter name.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// `[min, max]` pairs of the table: each `*_MIN` must stay at or below its `*_MAX`.
const RANGE_PAIRS: [(&str, &str); 4] = [
    ("SIM_GUST_F_MIN", "SIM_GUST_F_MAX"),
    ("SIM_GUST_D_MIN", "SIM_GUST_D_MAX"),
    ("SIM_GUST_GAP_MIN", "SIM_GUST_GAP_MAX"),
    ("SIM_GUST_T0_MIN", "SIM_GUST_T0_MAX"),
];

/// What [`Params::handle`] did with a message.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParamOutcome {
    /// Messages to send back, in order.
    pub replies: Vec<MavMessage>,
    /// The parameter a PARAM_SET changed (also set when the new value equals the old one).
    pub changed: Option<&'static str>,
}

/// The parameter table: values by name, and the PARAM_* message handling.
///
/// A parameter's `param_index` is its position in the table given to [`Params::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    defs: Vec<ParamDef>,
    system_id: u8,
}

impl Params {
    /// The system id the requests must address (the vehicle's own).
    pub fn set_system_id(&mut self, system_id: u8) {
        self.system_id = system_id;
    }

    /// A table in the given order. Names are expected to be unique and at most 16 bytes (as
    /// [`vehicle_params`] makes them); [`Params::try_new`] checks that.
    pub fn new(defs: Vec<ParamDef>) -> Self {
        Self {
            defs,
            system_id: VEHICLE_SYSTEM_ID,
        }
    }

    /// [`Params::new`], after checking every entry: a name of 1 to 16 ASCII characters, unique;
    /// a finite range with `min <= max`; a value of that range (finite for floats).
    pub fn try_new(defs: Vec<ParamDef>) -> Result<Self, ParamError> {
        for (k, d) in defs.iter().enumerate() {
            let bad = |reason: String| ParamError::InvalidDef {
                name: d.name.to_owned(),
                reason,
            };
            if d.name.is_empty() || d.name.len() > MAX_NAME_LEN || !d.name.is_ascii() {
                return Err(bad("name must be 1 to 16 ASCII characters".into()));
            }
            if defs[..k].iter().any(|o| o.name == d.name) {
                return Err(bad("duplicate name".into()));
            }
            if !(d.min.is_finite() && d.max.is_finite() && d.min <= d.max) {
                return Err(bad(format!("bad range [{}, {}]", d.min, d.max)));
            }
            if !in_range(d.value, d.min, d.max) {
                return Err(bad(format!(
                    "value {} outside [{}, {}]",
                    d.value, d.min, d.max
                )));
            }
        }
        Ok(Self {
            defs,
            system_id: VEHICLE_SYSTEM_ID,
        })
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.defs.len()
    }

    /// Whether the table is empty.
    pub fn is_empty(&self) -> bool {
        self.defs.is_empty()
    }

    /// The table, in `param_index` order.
    pub fn defs(&self) -> &[ParamDef] {
        &self.defs
    }

    /// The `param_index` of a name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.defs.iter().position(|d| d.name == name)
    }

    /// The current value of a parameter.
    pub fn get(&self, name: &str) -> Option<ParamValue> {
        self.index_of(name).map(|k| self.defs[k].value)
    }

    /// The current value as `f32` (an integer parameter converted).
    pub fn get_f32(&self, name: &str) -> Option<f32> {
        self.get(name).map(|v| v.as_f32())
    }

    /// The current value as `f64`, or `default` for an unknown name.
    pub fn f64_or(&self, name: &str, default: f64) -> f64 {
        self.get_f32(name).map_or(default, f64::from)
    }

    /// The current value of an integer parameter; `None` for unknown names and float parameters.
    pub fn get_i32(&self, name: &str) -> Option<i32> {
        match self.get(name)? {
            ParamValue::I32(v) => Some(v),
            ParamValue::F32(_) => None,
        }
    }

    /// Sets a parameter. Refused (and nothing changed) for an unknown name, a value of the other
    /// type, a NaN or infinite float, a value outside `[min, max]`, or a `SIM_GUST_*_MIN` above its
    /// `*_MAX` (or the reverse).
    pub fn set(&mut self, name: &str, value: ParamValue) -> Result<(), ParamError> {
        let k = self
            .index_of(name)
            .ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
        let def = &self.defs[k];
        let name = def.name;
        if !def.value.same_type(&value) {
            return Err(ParamError::TypeMismatch {
                name,
                expected: def.value.mav_type(),
                got: value.mav_type(),
            });
        }
        if let ParamValue::F32(v) = value
            && !v.is_finite()
        {
            return Err(ParamError::NotFinite { name });
        }
        if !in_range(value, def.min, def.max) {
            return Err(ParamError::OutOfRange {
                name,
                value,
                min: def.min,
                max: def.max,
            });
        }
        for (min_name, max_name) in RANGE_PAIRS {
            let order_broken = if name == min_name {
                self.get_f32(max_name).is_some_and(|hi| value.as_f32() > hi)
            } else if name == max_name {
                self.get_f32(min_name).is_some_and(|lo| value.as_f32() < lo)
            } else {
                false
            };
            if order_broken {
                return Err(ParamError::RangeOrder {
                    name,
                    value,
                    min_name,
                    max_name,
                });
            }
        }
        self.defs[k].value = value;
        Ok(())
    }

    /// Writes the `SIM_*` parameters into `wind`: `SIM_WIND_FIELD` 0 removes the field, 1 keeps a
    /// configured one or adds the hemicyl field; `SIM_GUST_ENABLE` 0 removes the random gusts, 1
    /// keeps or adds them (from [`RandomGustConfig::default`]) with the ranges of the `SIM_GUST_*`
    /// parameters, other gust settings (azimuth, shape) kept. A value whose `f32` equals the
    /// configuration's value rounded to `f32` leaves the configuration's `f64` untouched, so that
    /// applying an unchanged table changes nothing. Parameters missing from the table leave their
    /// fields as they are.
    pub fn apply_wind(&self, wind: &mut WindConfig) {
        match self.get_i32("SIM_WIND_FIELD") {
            Some(0) => wind.field = None,
            Some(_) if wind.field.is_none() => wind.field = Some(FieldSource::Hemicyl),
            _ => {}
        }
        self.merge("SIM_WIND_SPD", &mut wind.wind_speed_mean_m_s);
        self.merge("SIM_WIND_FORCE", &mut wind.wind_force_mean_n);
        match self.get_i32("SIM_GUST_ENABLE") {
            Some(0) => wind.random_gusts = None,
            Some(_) => {
                let g = wind
                    .random_gusts
                    .get_or_insert_with(RandomGustConfig::default);
                self.merge("SIM_GUST_F_MIN", &mut g.force_n[0]);
                self.merge("SIM_GUST_F_MAX", &mut g.force_n[1]);
                self.merge("SIM_GUST_D_MIN", &mut g.duration_s[0]);
                self.merge("SIM_GUST_D_MAX", &mut g.duration_s[1]);
                self.merge("SIM_GUST_GAP_MIN", &mut g.gap_s[0]);
                self.merge("SIM_GUST_GAP_MAX", &mut g.gap_s[1]);
                self.merge("SIM_GUST_T0_MIN", &mut g.first_start_s[0]);
                self.merge("SIM_GUST_T0_MAX", &mut g.first_start_s[1]);
            }
            None => {}
        }
    }

    fn merge(&self, name: &str, dst: &mut f64) {
        if let Some(v) = self.get_f32(name)
            && (*dst as f32) != v
        {
            *dst = f64::from(v);
        }
    }

    /// The PARAM_VALUE message of the parameter at `index` (`None` past the end).
    pub fn value_msg(&self, index: usize) -> Option<MavMessage> {
        let d = self.defs.get(index)?;
        Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: d.value.to_wire(),
            param_count: wire_u16(self.defs.len()),
            param_index: wire_u16(index),
            param_id: encode_param_id(d.name),
            param_type: d.value.mav_type(),
        }))
    }

    /// The PARAM_VALUE message of a parameter by name.
    pub fn value_msg_by_name(&self, name: &str) -> Option<MavMessage> {
        self.value_msg(self.index_of(name)?)
    }

    /// Handles one received message: PARAM_REQUEST_LIST (every PARAM_VALUE, in index order),
    /// PARAM_REQUEST_READ (one PARAM_VALUE, by `param_index`, or by name when it is negative),
    /// PARAM_SET (the new value echoed, or on refusal the unchanged value and a warning
    /// STATUSTEXT). An unknown name or index gets a warning STATUSTEXT only. Messages addressed to
    /// another system or component, and other message types, give an empty outcome.
    pub fn handle(&mut self, msg: &MavMessage) -> ParamOutcome {
        match msg {
            MavMessage::PARAM_REQUEST_LIST(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                ParamOutcome {
                    replies: (0..self.len()).filter_map(|k| self.value_msg(k)).collect(),
                    changed: None,
                }
            }
            MavMessage::PARAM_REQUEST_READ(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                let reply = if d.param_index >= 0 {
                    let k = d.param_index as usize;
                    self.value_msg(k).unwrap_or_else(|| {
                        warning(&format!("[pm] unknown param index: {}", d.param_index))
                    })
                } else {
                    match decode_param_id(&d.param_id) {
                        Some(name) => self.value_msg_by_name(name).unwrap_or_else(|| {
                            warning(&ParamError::Unknown(name.to_owned()).to_string())
                        }),
                        None => warning("[pm] param name is not UTF-8"),
                    }
                };
                ParamOutcome {
                    replies: vec![reply],
                    changed: None,
                }
            }
            MavMessage::PARAM_SET(d)
                if addressed_to(self.system_id, d.target_system, d.target_component) =>
            {
                self.handle_set(d)
            }
            _ => ParamOutcome::default(),
        }
    }

    fn handle_set(&mut self, d: &PARAM_SET_DATA) -> ParamOutcome {
        let Some(name) = decode_param_id(&d.param_id) else {
            return ParamOutcome {
                replies: vec![warning("[pm] param name is not UTF-8")],
                changed: None,
            };
        };
        let Some(k) = self.index_of(name) else {
            return ParamOutcome {
                replies: vec![warning(&format!(
                    "[pm] {}",
                    ParamError::Unknown(name.to_owned())
                ))],
                changed: None,
            };
        };
        let def_name = self.defs[k].name;
        let result = match ParamValue::from_wire(d.param_value, d.param_type) {
            Ok(value) => self.set(def_name, value),
            Err(ParamError::UnsupportedType(got)) => Err(ParamError::TypeMismatch {
                name: def_name,
                expected: self.defs[k].value.mav_type(),
                got,
            }),
            Err(e) => Err(e),
        };
        let echo = self.value_msg(k);
        match result {
            Ok(()) => {
                tracing::info!(param = def_name, value = %self.defs[k].value, "parameter set");
                ParamOutcome {
                    replies: echo.into_iter().collect(),
                    changed: Some(def_name),
                }
            }
            Err(e) => {
                tracing::warn!(param = def_name, error = %e, "parameter set refused");
                let mut replies: Vec<MavMessage> = echo.into_iter().collect();
                replies.push(warning(&format!("[pm] {e}")));
                ParamOutcome {
                    replies,
                    changed: None,
                }
            }
        }
    }
}

fn warning(text: &str) -> MavMessage {
    statustext(MavSeverity::MAV_SEVERITY_WARNING, text)
}

fn wire_u16(n: usize) -> u16 {
    u16::try_from(n).unwrap_or(u16::MAX)
}

fn in_range(value: ParamValue, min: f32, max: f32) -> bool {
    match value {
        ParamValue::I32(v) => {
            let v = f64::from(v);
            v >= f64::from(min) && v <= f64::from(max)
        }
        ParamValue::F32(v) => v >= min && v <= max,
    }
}

#[cfg(test)]
mod tests {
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
}
