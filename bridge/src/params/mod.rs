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
    /// The values the table was built with, in `param_index` order.
    defaults: Vec<ParamValue>,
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
            defaults: defs.iter().map(|d| d.value).collect(),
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
            defaults: defs.iter().map(|d| d.value).collect(),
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

    /// The default (the value the table was built with) of the parameter at `index`.
    pub fn default_at(&self, index: usize) -> Option<ParamValue> {
        self.defaults.get(index).copied()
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
mod tests;
