//! A payload's fields by name, read from its ROS 2 schema text: what `compare` reports and what
//! `dump` prints, for every message type with no per-type code.
//!
//! The schema is the layout (a unit test in `shared` checks it against each struct), so walking
//! it over the raw bytes reads each field where the struct keeps it.

use fes_shared::messages::Message;

/// A scalar type of the schemas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    F64,
    U64,
    U32,
}

impl Kind {
    fn size(self) -> usize {
        match self {
            Self::F64 | Self::U64 => 8,
            Self::U32 => 4,
        }
    }
}

/// One schema field (`float64[4] x_avg` is one field of 4 elements).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    pub name: String,
    pub kind: Kind,
    pub len: usize,
    pub offset: usize,
}

/// One element's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    F64(f64),
    U64(u64),
    U32(u32),
}

impl Value {
    /// The bits, so that NaN equals the same NaN and -0.0 differs from 0.0.
    pub fn bits(self) -> u64 {
        match self {
            Self::F64(v) => v.to_bits(),
            Self::U64(v) => v,
            Self::U32(v) => u64::from(v),
        }
    }
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            // `{:?}` prints the shortest text that reads back to the same f64.
            Self::F64(v) => write!(f, "{v:?}"),
            Self::U64(v) => write!(f, "{v}"),
            Self::U32(v) => write!(f, "{v}"),
        }
    }
}

/// The fields of `M`, in layout order.
pub fn fields<M: Message>() -> Vec<Field> {
    let mut offset = 0;
    let mut out = Vec::new();
    for line in M::SCHEMA.lines().map(str::trim).filter(|l| !l.is_empty()) {
        let (ty, name) = line
            .split_once(' ')
            .unwrap_or_else(|| panic!("schema line '{line}' of {}", M::SCHEMA_NAME));
        let (base, len) = match ty.split_once('[') {
            Some((base, n)) => (base, n.trim_end_matches(']').parse().expect("array length")),
            None => (ty, 1),
        };
        let kind = match base {
            "float64" => Kind::F64,
            "uint64" => Kind::U64,
            "uint32" => Kind::U32,
            other => panic!("type {other} in schema {} is not supported", M::SCHEMA_NAME),
        };
        out.push(Field {
            name: name.trim().to_owned(),
            kind,
            len,
            offset,
        });
        offset += kind.size() * len;
    }
    assert_eq!(
        offset,
        std::mem::size_of::<M>(),
        "schema {} does not cover its struct",
        M::SCHEMA_NAME
    );
    out
}

/// Element `i` of `field` in a payload's bytes.
pub fn value(bytes: &[u8], field: &Field, i: usize) -> Value {
    let at = field.offset + i * field.kind.size();
    let take = |n: usize| &bytes[at..at + n];
    match field.kind {
        Kind::F64 => Value::F64(f64::from_le_bytes(take(8).try_into().unwrap())),
        Kind::U64 => Value::U64(u64::from_le_bytes(take(8).try_into().unwrap())),
        Kind::U32 => Value::U32(u32::from_le_bytes(take(4).try_into().unwrap())),
    }
}

/// The first field (with element index) where `a` and `b` differ, ignoring `skip`.
pub fn first_difference<M: Message>(
    fields: &[Field],
    a: &M,
    b: &M,
    skip: &[&str],
) -> Option<(String, Value, Value)> {
    let (ab, bb) = (a.as_bytes(), b.as_bytes());
    for f in fields.iter().filter(|f| !skip.contains(&f.name.as_str())) {
        for i in 0..f.len {
            let (va, vb) = (value(ab, f, i), value(bb, f, i));
            if va.bits() != vb.bits() {
                let name = if f.len > 1 {
                    format!("{}[{i}]", f.name)
                } else {
                    f.name.clone()
                };
                return Some((name, va, vb));
            }
        }
    }
    None
}

/// A value as JSON: integers exactly, finite floats as the shortest decimal that reads back to
/// the same bits, non-finite floats as the strings `NaN`, `inf`, `-inf` (JSON has no number for
/// them).
fn json(v: Value) -> serde_json::Value {
    match v {
        Value::F64(x) if x.is_finite() => serde_json::Number::from_f64(x)
            .map_or_else(|| serde_json::Value::String(x.to_string()), Into::into),
        Value::F64(x) if x.is_nan() => "NaN".into(),
        Value::F64(x) => (if x > 0.0 { "inf" } else { "-inf" }).into(),
        Value::U64(x) => x.into(),
        Value::U32(x) => x.into(),
    }
}

/// A message as a JSON object of its schema fields (arrays for `float64[4]`).
pub fn to_json<M: Message>(fields: &[Field], m: &M) -> serde_json::Value {
    let bytes = m.as_bytes();
    let mut obj = serde_json::Map::new();
    for f in fields {
        let v = if f.len == 1 {
            json(value(bytes, f, 0))
        } else {
            (0..f.len).map(|i| json(value(bytes, f, i))).collect()
        };
        obj.insert(f.name.clone(), v);
    }
    obj.into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use fes_shared::messages::{Calibration, Command, Estimate, Sample, Status};

    #[test]
    fn every_schema_walks_to_its_struct_size() {
        // `fields` asserts the walk ends at the struct's size.
        assert_eq!(fields::<Sample>()[0].name, "seq");
        assert_eq!(fields::<Estimate>().len(), 10);
        fields::<Command>();
        fields::<Calibration>();
        fields::<Status>();
    }

    #[test]
    fn values_are_read_where_the_struct_keeps_them() {
        let e = Estimate {
            seq: 7,
            x_avg: [1.0, 2.0, -0.0, f64::NAN],
            flags: 3,
            ..Estimate::default()
        };
        let f = fields::<Estimate>();
        let by_name = |n: &str| f.iter().find(|x| x.name == n).unwrap();
        assert_eq!(value(e.as_bytes(), by_name("seq"), 0), Value::U64(7));
        assert_eq!(value(e.as_bytes(), by_name("x_avg"), 1), Value::F64(2.0));
        assert_eq!(value(e.as_bytes(), by_name("flags"), 0), Value::U32(3));
    }

    #[test]
    fn json_keeps_every_value() {
        let e = Estimate {
            seq: u64::MAX,
            tau_pf_nm: 0.1,
            x_avg: [f64::NAN, f64::INFINITY, -0.0, 1e-300],
            ..Estimate::default()
        };
        let j = to_json(&fields::<Estimate>(), &e);
        assert_eq!(j["seq"], serde_json::json!(u64::MAX));
        assert_eq!(j["tau_pf_nm"].as_f64(), Some(0.1));
        assert_eq!(j["x_avg"][0], "NaN");
        assert_eq!(j["x_avg"][1], "inf");
        assert_eq!(
            j["x_avg"][2].as_f64().map(f64::to_bits),
            Some((-0.0f64).to_bits())
        );
        assert_eq!(j["x_avg"][3].as_f64(), Some(1e-300));
    }

    /// `dump` prints these lines for other programs: read back, every float has its bits
    /// (needs serde_json's `float_roundtrip`; without it 2.335842877816245 comes back an ulp off).
    #[test]
    fn dumped_text_reads_back_bit_for_bit() {
        let hard = [2.335842877816245, 5e-324, 0.1 + 0.2, 1.7976931348623157e308];
        let e = Estimate {
            tau_pf_nm: 2.3358428778162446,
            x_avg: hard,
            ..Estimate::default()
        };
        let text = to_json(&fields::<Estimate>(), &e).to_string();
        let back: serde_json::Value = serde_json::from_str(&text).unwrap();
        let bits = |v: &serde_json::Value| v.as_f64().map(f64::to_bits);
        assert_eq!(
            bits(&back["tau_pf_nm"]),
            Some(e.tau_pf_nm.to_bits()),
            "{text}"
        );
        for (i, x) in hard.iter().enumerate() {
            assert_eq!(bits(&back["x_avg"][i]), Some(x.to_bits()), "{text}");
        }
    }

    #[test]
    fn first_difference_names_the_element_and_sees_sign_and_nan() {
        let f = fields::<Estimate>();
        let a = Estimate {
            x_avg: [1.0, 2.0, 0.0, f64::NAN],
            t_publish_ns: 1,
            ..Estimate::default()
        };
        let mut b = a;
        b.t_publish_ns = 2;
        assert_eq!(first_difference(&f, &a, &b, &["t_publish_ns"]), None);
        b.x_avg[2] = -0.0;
        let (name, va, vb) = first_difference(&f, &a, &b, &["t_publish_ns"]).unwrap();
        assert_eq!(name, "x_avg[2]");
        assert_eq!(
            (va.to_string(), vb.to_string()),
            ("0.0".into(), "-0.0".into())
        );
    }
}
