//! Decodes any payload into JSON from its published layout table alone.
//!
//! `probe echo` uses this instead of per-type printing code, so what it prints is exactly what
//! a C or Python peer reading `ipc-schema/README.md` would read: the table is exercised by
//! every echo.

use ipc_schema::layout::{FieldLayout, Layout};
use ipc_schema::Stamp;
use serde_json::{Map, Value};

/// The fields of a nested payload, by C name.
fn nested(c_name: &str) -> Option<Vec<FieldLayout>> {
    (c_name == Stamp::C_NAME).then(Stamp::fields)
}

fn scalar(bytes: &[u8], base: &str) -> Option<Value> {
    macro_rules! num {
        ($t:ty) => {{
            let v = <$t>::from_ne_bytes(bytes.try_into().ok()?);
            Value::from(v)
        }};
    }
    Some(match base {
        "uint8_t" => num!(u8),
        "uint16_t" => num!(u16),
        "uint32_t" => num!(u32),
        "uint64_t" => num!(u64),
        "int8_t" => num!(i8),
        "int16_t" => num!(i16),
        "int32_t" => num!(i32),
        "int64_t" => num!(i64),
        // JSON has no NaN: non-finite floats print as null.
        "float" => f32::from_ne_bytes(bytes.try_into().ok()?).into(),
        "double" => f64::from_ne_bytes(bytes.try_into().ok()?).into(),
        other => Value::Object(decode_fields(bytes, &nested(other)?)),
    })
}

fn field(bytes: &[u8], f: &FieldLayout) -> Value {
    let raw = &bytes[f.offset..f.offset + f.size];
    let (base, count) = match f.c_type.split_once('[') {
        Some((b, n)) => (b, n.trim_end_matches(']').parse::<usize>().unwrap_or(1)),
        None => (f.c_type.as_str(), 0),
    };
    if count == 0 {
        return scalar(raw, base).unwrap_or(Value::Null);
    }
    let width = f.size / count;
    Value::Array(raw.chunks_exact(width).map(|c| scalar(c, base).unwrap_or(Value::Null)).collect())
}

/// Decodes `bytes` (one payload) with `fields`; padding fields are left out.
pub fn decode_fields(bytes: &[u8], fields: &[FieldLayout]) -> Map<String, Value> {
    fields
        .iter()
        .filter(|f| !f.name.starts_with("_pad") && f.offset + f.size <= bytes.len())
        .map(|f| (f.name.to_string(), field(bytes, f)))
        .collect()
}

/// Decodes one value of a payload type through its layout table.
pub fn decode<T: Layout + Copy>(value: &T) -> Map<String, Value> {
    // SAFETY: `T` is a `#[repr(C)]` payload without implicit padding (asserted in the schema
    // tests), so all its bytes are initialised.
    let bytes = unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) };
    decode_fields(bytes, &T::fields())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::{RobotState, TrackSample};

    #[test]
    fn decodes_scalars_arrays_and_nested_stamps() {
        let s = TrackSample {
            stamp: Stamp { data_time_us: -5, publish_time_ns: 7 },
            sequence: 3,
            trajectory_id: 9,
            sampling: 2,
            flags: 1,
            t_us: 123,
            dt_us: 4,
            x_px: 1.5,
            y_px: -2.25,
            ..Default::default()
        };
        let j = Value::Object(decode(&s));
        assert_eq!(j["stamp"]["data_time_us"], -5);
        assert_eq!(j["stamp"]["publish_time_ns"], 7);
        assert_eq!(j["sequence"], 3);
        assert_eq!(j["sampling"], 2);
        assert_eq!(j["x_px"], 1.5);
        assert_eq!(j["y_px"], -2.25);
        assert!(j.get("_pad").is_none());
        let r = RobotState { q: [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.5], ..Default::default() };
        assert_eq!(Value::Object(decode(&r))["q"][6], 6.5);
    }
}
