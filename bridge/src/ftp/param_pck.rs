//! `@PARAM/param.pck`: the parameter table in ArduPilot's packed format, as PX4's
//! `mavlink_ftp_param.cpp` serves it over MAVLink FTP (and QGroundControl and MAVProxy read it).
//!
//! - Header (little-endian): magic `0x671B` (`0x671C` with defaults), the number of parameters in
//!   the file, the number of parameters on the vehicle.
//! - Per parameter: a byte of type (3 int32, 4 float; 1 int8 and 2 int16 are read on upload) with
//!   flags in its high nibble (0x10: a default follows the value); a byte of the length the name
//!   shares with the previous one (low nibble) and the length of the rest minus one (high nibble);
//!   the rest of the name; the value (4 bytes); the default when flagged. A name equal to the
//!   previous one (cannot be) would repeat its last character.
//! - Zero bytes before an entry are padding: an entry's value (and default) never straddle a
//!   [`MAX_DATA`](super::MAX_DATA)-byte block, so a reader can take each FTP packet on its own.
//! - Query (`@PARAM/param.pck?start=N&count=M&withdefaults=1`): the parameters from index `start`,
//!   at most `count` (0: all); `withdefaults=1` adds the default of each parameter whose value
//!   differs from it (an unflagged parameter is at its default). `start` past the table, `count`
//!   of 65535 or more, or `withdefaults` other than 0 or 1: refused. Unknown keys are ignored.
//! - Upload (PX4's `ParamPckFile::write`): a file with magic `0x671B`, a length field equal to the
//!   bytes written, no flags, and as many entries as its header says. Each known parameter is set
//!   (converted to its type: a float to an integer parameter truncates); an unknown name, or a value
//!   the table refuses (range, NaN), is skipped.

use crate::params::{ParamValue, Params};

/// The served path (a `?` query may follow).
pub const PATH: &[u8] = b"@PARAM/param.pck";
/// Magic of a file without defaults.
pub const MAGIC: u16 = 0x671B;
/// Magic of a file with defaults.
pub const MAGIC_WITH_DEFAULTS: u16 = 0x671C;
/// Header bytes.
pub const HEADER_LEN: usize = 6;
const TYPE_INT8: u8 = 1;
const TYPE_INT16: u8 = 2;
const TYPE_INT32: u8 = 3;
const TYPE_FLOAT: u8 = 4;
const FLAG_DEFAULT: u8 = 0x10;
const MAX_NAME: usize = 16;

/// Why a `param.pck` could not be made or read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PckError {
    /// A query value PX4 refuses.
    #[error("bad param.pck query: {0}")]
    Query(String),
    /// Not a packed parameter file.
    #[error("bad param.pck magic {0:#06x}")]
    Magic(u16),
    /// The header's length or count does not match the contents.
    #[error("param.pck header says {header}, the file has {found}")]
    Mismatch {
        /// What the header says.
        header: usize,
        /// What the file has.
        found: usize,
    },
    /// An entry that cannot be decoded, at this offset.
    #[error("malformed param.pck entry at byte {0}")]
    Entry(usize),
    /// A parameter name that cannot be packed.
    #[error("parameter name {0:?} cannot be packed")]
    Name(String),
}

/// Whether `path` is `@PARAM/param.pck`, with or without a query.
pub fn is_param_path(path: &[u8]) -> bool {
    path.strip_prefix(PATH)
        .is_some_and(|rest| rest.is_empty() || rest[0] == b'?')
}

/// A download's query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Query {
    /// First parameter index.
    pub start: usize,
    /// Parameters at most (0: all).
    pub count: usize,
    /// Whether defaults are added.
    pub with_defaults: bool,
}

impl Query {
    /// The query of `path` (PX4's parsing: decimal numbers, a bad number reads as 0).
    pub fn parse(path: &[u8]) -> Result<Self, PckError> {
        let mut q = Query::default();
        let text = String::from_utf8_lossy(path);
        let Some((_, query)) = text.split_once('?') else {
            return Ok(q);
        };
        for kv in query.split('&') {
            let (key, value) = kv.split_once('=').unwrap_or((kv, ""));
            let digits: String = value.chars().take_while(char::is_ascii_digit).collect();
            let n: usize = digits.parse().unwrap_or(0);
            match key {
                "start" => q.start = n,
                "count" => q.count = n,
                "withdefaults" => match n {
                    0 | 1 => q.with_defaults = n == 1,
                    _ => return Err(PckError::Query(kv.to_owned())),
                },
                _ => {}
            }
        }
        if q.count >= usize::from(u16::MAX) {
            return Err(PckError::Query(format!("count={}", q.count)));
        }
        Ok(q)
    }
}

/// One decoded entry.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Parameter name.
    pub name: String,
    /// Its value.
    pub value: ParamValue,
    /// Its default, when the file carries one.
    pub default: Option<ParamValue>,
}

/// A decoded file.
#[derive(Debug, Clone, PartialEq)]
pub struct Pck {
    /// The header's magic.
    pub magic: u16,
    /// The header's parameter count of the file.
    pub num: u16,
    /// The header's third field: parameters on the vehicle (in an upload: the file's length).
    pub total: u16,
    /// The entries, in file order.
    pub entries: Vec<Entry>,
}

fn bits(v: ParamValue) -> [u8; 4] {
    match v {
        ParamValue::I32(i) => i.to_le_bytes(),
        ParamValue::F32(f) => f.to_le_bytes(),
    }
}

/// Packs `params` as `query` asks, with `block` the FTP data size the padding keeps values within;
/// a default is [`Params::default_at`].
pub fn encode(params: &Params, query: Query, block: usize) -> Result<Vec<u8>, PckError> {
    let defs = params.defs();
    if query.start >= defs.len() || block == 0 {
        return Err(PckError::Query(format!("start={}", query.start)));
    }
    let mut num = defs.len() - query.start;
    if query.count > 0 && query.count < num {
        num = query.count;
    }
    let wire = |n: usize| u16::try_from(n).map_err(|_| PckError::Query(format!("{n} parameters")));
    let magic = if query.with_defaults {
        MAGIC_WITH_DEFAULTS
    } else {
        MAGIC
    };
    let mut out = Vec::with_capacity(HEADER_LEN + num * 16);
    out.extend_from_slice(&magic.to_le_bytes());
    out.extend_from_slice(&wire(num)?.to_le_bytes());
    out.extend_from_slice(&wire(defs.len())?.to_le_bytes());
    let mut prev: &[u8] = b"";
    for (k, d) in defs.iter().enumerate().skip(query.start).take(num) {
        let name = d.name.as_bytes();
        if name.is_empty() || name.len() > MAX_NAME {
            return Err(PckError::Name(d.name.to_owned()));
        }
        let mut common = name.iter().zip(prev).take_while(|(a, b)| a == b).count();
        if common == name.len() {
            common -= 1; // the encoding has no empty rest
        }
        let rest = &name[common..];
        let default = params
            .default_at(k)
            .map(bits)
            .filter(|b| query.with_defaults && *b != bits(d.value));
        let data_len = 4 + if default.is_some() { 4 } else { 0 };
        let packed_len = 2 + rest.len() + data_len;
        let end_mod = (out.len() + packed_len) % block;
        if end_mod > 0 && end_mod < data_len {
            out.resize(out.len() + data_len - end_mod, 0);
        }
        let kind = match d.value {
            ParamValue::I32(_) => TYPE_INT32,
            ParamValue::F32(_) => TYPE_FLOAT,
        };
        out.push(kind | if default.is_some() { FLAG_DEFAULT } else { 0 });
        // common < 16 and rest.len() in 1..=16: each fits its nibble
        out.push(common as u8 | (((rest.len() - 1) as u8) << 4));
        out.extend_from_slice(rest);
        out.extend_from_slice(&bits(d.value));
        if let Some(b) = default {
            out.extend_from_slice(&b);
        }
        prev = name;
    }
    Ok(out)
}

fn raw_value(kind: u8, raw: &[u8]) -> Option<ParamValue> {
    let four = |r: &[u8]| r.get(..4).and_then(|s| <[u8; 4]>::try_from(s).ok());
    match kind {
        TYPE_INT8 => raw.first().map(|&b| ParamValue::I32(i32::from(b as i8))),
        TYPE_INT16 => raw
            .get(..2)
            .map(|s| ParamValue::I32(i32::from(i16::from_le_bytes([s[0], s[1]])))),
        TYPE_INT32 => four(raw).map(|b| ParamValue::I32(i32::from_le_bytes(b))),
        TYPE_FLOAT => four(raw).map(|b| ParamValue::F32(f32::from_le_bytes(b))),
        _ => None,
    }
}

fn value_len(kind: u8) -> usize {
    match kind {
        TYPE_INT8 => 1,
        TYPE_INT16 => 2,
        TYPE_INT32 | TYPE_FLOAT => 4,
        _ => 0,
    }
}

/// Decodes a file (either magic; padding skipped); the header's count must match the entries.
pub fn decode(data: &[u8]) -> Result<Pck, PckError> {
    let header = data.get(..HEADER_LEN).ok_or(PckError::Mismatch {
        header: HEADER_LEN,
        found: data.len(),
    })?;
    let word = |k: usize| u16::from_le_bytes([header[k], header[k + 1]]);
    let (magic, num, total) = (word(0), word(2), word(4));
    if magic != MAGIC && magic != MAGIC_WITH_DEFAULTS {
        return Err(PckError::Magic(magic));
    }
    let mut entries = Vec::new();
    let mut prev = String::new();
    let mut i = HEADER_LEN;
    while i < data.len() {
        if data[i] == 0 {
            i += 1;
            continue;
        }
        let at = i;
        let (&t, &l) = data
            .get(i)
            .zip(data.get(i + 1))
            .ok_or(PckError::Entry(at))?;
        let kind = t & 0x0F;
        let has_default = t & FLAG_DEFAULT != 0;
        let common = usize::from(l & 0x0F);
        let rest = usize::from(l >> 4) + 1;
        let vlen = value_len(kind);
        if t >> 4 > 1 || vlen == 0 || common > prev.len() || common + rest > MAX_NAME {
            return Err(PckError::Entry(at));
        }
        i += 2;
        let tail = data.get(i..i + rest).ok_or(PckError::Entry(at))?;
        let tail = std::str::from_utf8(tail).map_err(|_| PckError::Entry(at))?;
        let name = format!("{}{}", &prev[..common], tail);
        i += rest;
        let value = data
            .get(i..i + vlen)
            .and_then(|r| raw_value(kind, r))
            .ok_or(PckError::Entry(at))?;
        i += vlen;
        let default = if has_default {
            let d = data
                .get(i..i + vlen)
                .and_then(|r| raw_value(kind, r))
                .ok_or(PckError::Entry(at))?;
            i += vlen;
            Some(d)
        } else {
            None
        };
        prev.clone_from(&name);
        entries.push(Entry {
            name,
            value,
            default,
        });
    }
    if entries.len() != usize::from(num) {
        return Err(PckError::Mismatch {
            header: usize::from(num),
            found: entries.len(),
        });
    }
    Ok(Pck {
        magic,
        num,
        total,
        entries,
    })
}

/// Decodes an uploaded file by PX4's rules (magic `0x671B`, the length field equal to the file's
/// length, no defaults) and sets each entry in `params`: the names set, in order.
pub fn apply_upload(data: &[u8], params: &mut Params) -> Result<Vec<String>, PckError> {
    let pck = decode(data)?;
    if pck.magic != MAGIC {
        return Err(PckError::Magic(pck.magic));
    }
    if usize::from(pck.total) != data.len() {
        return Err(PckError::Mismatch {
            header: usize::from(pck.total),
            found: data.len(),
        });
    }
    if let Some(k) = pck.entries.iter().position(|e| e.default.is_some()) {
        return Err(PckError::Entry(k));
    }
    let mut set = Vec::new();
    for e in pck.entries {
        let Some(current) = params.get(&e.name) else {
            tracing::debug!(name = %e.name, "param.pck upload: unknown parameter skipped");
            continue;
        };
        let value = match (current, e.value) {
            (ParamValue::I32(_), ParamValue::F32(f)) => ParamValue::I32(f as i32),
            (ParamValue::F32(_), ParamValue::I32(i)) => ParamValue::F32(i as f32),
            (_, v) => v,
        };
        match params.set(&e.name, value) {
            Ok(()) => set.push(e.name),
            Err(err) => tracing::warn!(%err, "param.pck upload: parameter skipped"),
        }
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::vehicle_params;
    use gustpilot_sim::wind::WindConfig;

    fn table() -> Params {
        Params::new(vehicle_params(0.5, &WindConfig::default()))
    }

    #[test]
    fn path_and_query() {
        assert!(is_param_path(b"@PARAM/param.pck"));
        assert!(is_param_path(b"@PARAM/param.pck?withdefaults=1"));
        assert!(!is_param_path(b"@PARAM/param.pckx"));
        assert!(!is_param_path(b"@PARAM/other"));
        assert!(!is_param_path(b"/fs/microsd/param.pck"));
        let q = Query::parse(b"@PARAM/param.pck?start=1&count=2&withdefaults=1").unwrap();
        assert_eq!(
            q,
            Query {
                start: 1,
                count: 2,
                with_defaults: true
            }
        );
        assert!(Query::parse(b"@PARAM/param.pck?unknown=1").is_ok());
        assert!(Query::parse(b"@PARAM/param.pck?withdefaults=2").is_err());
        assert!(Query::parse(b"@PARAM/param.pck?count=65535").is_err());
        let p = table();
        let past = Query {
            start: p.len(),
            ..Query::default()
        };
        assert!(encode(&p, past, 239).is_err());
    }

    #[test]
    fn round_trip_against_the_table() {
        let mut p = table();
        p.set("NAV_ACC_RAD", ParamValue::F32(3.5)).unwrap();
        for with_defaults in [false, true] {
            let q = Query {
                with_defaults,
                ..Query::default()
            };
            let data = encode(&p, q, 239).unwrap();
            let pck = decode(&data).unwrap();
            assert_eq!(
                pck.magic,
                if with_defaults {
                    MAGIC_WITH_DEFAULTS
                } else {
                    MAGIC
                }
            );
            assert_eq!(usize::from(pck.num), p.len());
            assert_eq!(usize::from(pck.total), p.len());
            assert_eq!(pck.entries.len(), p.len());
            for (e, d) in pck.entries.iter().zip(p.defs()) {
                assert_eq!(e.name, d.name);
                assert_eq!(bits(e.value), bits(d.value), "{}", d.name);
                assert_eq!(
                    std::mem::discriminant(&e.value),
                    std::mem::discriminant(&d.value)
                );
                let expect_default = with_defaults && d.name == "NAV_ACC_RAD";
                assert_eq!(e.default.is_some(), expect_default, "{}", d.name);
            }
            // no value straddles a 239-byte block
            let mut i = HEADER_LEN;
            while i < data.len() {
                if data[i] == 0 {
                    i += 1;
                    continue;
                }
                let rest = usize::from(data[i + 1] >> 4) + 1;
                let dlen = if data[i] & FLAG_DEFAULT != 0 { 8 } else { 4 };
                let v = i + 2 + rest;
                assert_eq!(v / 239, (v + dlen - 1) / 239, "value at {v} straddles");
                i = v + dlen;
            }
        }
    }

    #[test]
    fn start_and_count() {
        let p = table();
        let q = Query {
            start: 2,
            count: 3,
            with_defaults: false,
        };
        let pck = decode(&encode(&p, q, 239).unwrap()).unwrap();
        assert_eq!(pck.num, 3);
        assert_eq!(usize::from(pck.total), p.len());
        let names: Vec<&str> = pck.entries.iter().map(|e| e.name.as_str()).collect();
        let want: Vec<&str> = p.defs()[2..5].iter().map(|d| d.name).collect();
        assert_eq!(names, want);
    }

    fn one_float(name: &str, v: f32) -> Vec<u8> {
        let mut body = vec![TYPE_FLOAT, ((name.len() - 1) as u8) << 4];
        body.extend_from_slice(name.as_bytes());
        body.extend_from_slice(&v.to_le_bytes());
        let mut out = MAGIC.to_le_bytes().to_vec();
        out.extend_from_slice(&1u16.to_le_bytes());
        out.extend_from_slice(&((HEADER_LEN + body.len()) as u16).to_le_bytes());
        out.extend_from_slice(&body);
        out
    }

    #[test]
    fn upload_sets_known_parameters() {
        let mut p = table();
        let data = one_float("NAV_ACC_RAD", 4.25);
        assert_eq!(
            apply_upload(&data, &mut p).unwrap(),
            vec!["NAV_ACC_RAD".to_owned()]
        );
        assert_eq!(p.get_f32("NAV_ACC_RAD"), Some(4.25));
        // unknown names are skipped, not refused
        assert_eq!(
            apply_upload(&one_float("NO_SUCH_PARAM", 1.0), &mut p).unwrap(),
            Vec::<String>::new()
        );
    }

    #[test]
    fn upload_refuses_bad_files() {
        let mut p = table();
        let before = p.clone();
        let good = one_float("NAV_ACC_RAD", 4.25);
        let mut wrong_len = good.clone();
        wrong_len[4] += 1;
        assert!(matches!(
            apply_upload(&wrong_len, &mut p),
            Err(PckError::Mismatch { .. })
        ));
        let mut defaults_magic = good.clone();
        defaults_magic[..2].copy_from_slice(&MAGIC_WITH_DEFAULTS.to_le_bytes());
        assert!(matches!(
            apply_upload(&defaults_magic, &mut p),
            Err(PckError::Magic(_))
        ));
        let mut count = good.clone();
        count[2] = 2;
        assert!(matches!(
            apply_upload(&count, &mut p),
            Err(PckError::Mismatch { .. })
        ));
        assert!(apply_upload(&good[..good.len() - 1], &mut p).is_err());
        assert!(apply_upload(&[0x1B], &mut p).is_err());
        assert_eq!(p, before);
    }

    #[test]
    fn whole_table_upload_round_trip() {
        let mut p = table();
        p.set("NAV_ACC_RAD", ParamValue::F32(3.5)).unwrap();
        let mut data = encode(&p, Query::default(), 239).unwrap();
        let len = (data.len() as u16).to_le_bytes();
        data[4..6].copy_from_slice(&len);
        let mut fresh = table();
        let set = apply_upload(&data, &mut fresh).unwrap();
        assert_eq!(set.len(), p.len() - count_refused(&p));
        assert_eq!(fresh.get_f32("NAV_ACC_RAD"), Some(3.5));
    }

    fn count_refused(p: &Params) -> usize {
        let mut t = table();
        p.defs()
            .iter()
            .filter(|d| t.set(d.name, d.value).is_err())
            .count()
    }
}
