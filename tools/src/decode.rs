//! Decodes any payload into JSON from its published layout table alone.
//!
//! `probe echo` uses this instead of per-type printing code, so what it prints is exactly what
//! a C or Python peer reading `ipc-schema/README.md` would read: the table is exercised by
//! every echo.

use ipc_schema::Stamp;
use ipc_schema::layout::{FieldLayout, Layout};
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
    if base == "uint8_t" && count >= BASE64_MIN_LEN {
        let used = raw.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
        return Value::String(base64_encode(&raw[..used]));
    }
    let width = f.size / count;
    Value::Array(
        raw.chunks_exact(width)
            .map(|c| scalar(c, base).unwrap_or(Value::Null))
            .collect(),
    )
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
    let bytes =
        unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) };
    decode_fields(bytes, &T::fields())
}

// ---------------------------------------------------------------------------------------------
// Big byte arrays (the frame's pixels) as base64 strings.

/// `uint8_t` arrays longer than this are a base64 string in JSON instead of a number array.
pub const BASE64_MIN_LEN: usize = 65;

const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 (RFC 4648, with `=` padding).
pub fn base64_encode(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(B64[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// Decodes standard base64 (padding optional); `None` on any other character.
pub fn base64_decode(text: &str) -> Option<Vec<u8>> {
    let text = text.trim_end_matches('=');
    let mut out = Vec::with_capacity(text.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0u32);
    for c in text.bytes() {
        let v = B64.iter().position(|&b| b == c)? as u32;
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    // A single leftover character (6 bits) cannot end valid base64.
    (bits < 6).then_some(out)
}

// ---------------------------------------------------------------------------------------------
// The reverse direction: JSON → payload bytes, through the same layout table.

/// The base C type and element count of a field (`double[7]` → (`double`, Some(7))).
fn split_type(c_type: &str) -> (&str, Option<usize>) {
    match c_type.split_once('[') {
        Some((b, n)) => (b, n.trim_end_matches(']').parse::<usize>().ok()),
        None => (c_type, None),
    }
}

fn int_range(base: &str) -> Option<(i128, i128)> {
    Some(match base {
        "uint8_t" => (0, u8::MAX.into()),
        "uint16_t" => (0, u16::MAX.into()),
        "uint32_t" => (0, u32::MAX.into()),
        "uint64_t" => (0, u64::MAX.into()),
        "int8_t" => (i8::MIN.into(), i8::MAX.into()),
        "int16_t" => (i16::MIN.into(), i16::MAX.into()),
        "int32_t" => (i32::MIN.into(), i32::MAX.into()),
        "int64_t" => (i64::MIN.into(), i64::MAX.into()),
        _ => return None,
    })
}

fn short(v: &Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 40 {
        format!("{}…", s.chars().take(40).collect::<String>())
    } else {
        s
    }
}

fn encode_scalar(v: &Value, base: &str, out: &mut [u8], path: &str) -> Result<(), String> {
    if let Some((lo, hi)) = int_range(base) {
        let n = v
            .as_i64()
            .map(i128::from)
            .or_else(|| v.as_u64().map(i128::from))
            .filter(|n| (lo..=hi).contains(n))
            .ok_or_else(|| {
                format!(
                    "field `{path}`: expected an integer in {base} range, got {}",
                    short(v)
                )
            })?;
        // Two's complement, little-endian, truncated to the field width.
        out.copy_from_slice(&n.to_le_bytes()[..out.len()]);
        return Ok(());
    }
    match base {
        "float" | "double" => {
            let x = match v {
                // JSON has no NaN or infinity: `decode` writes them as null.
                Value::Null => f64::NAN,
                v => v.as_f64().ok_or_else(|| {
                    format!(
                        "field `{path}`: expected a number or null, got {}",
                        short(v)
                    )
                })?,
            };
            if base == "float" {
                let f = x as f32;
                if x.is_finite() && !f.is_finite() {
                    return Err(format!("field `{path}`: {x} does not fit a float"));
                }
                out.copy_from_slice(&f.to_le_bytes());
            } else {
                out.copy_from_slice(&x.to_le_bytes());
            }
            Ok(())
        }
        other => {
            let fields =
                nested(other).ok_or_else(|| format!("field `{path}`: unknown C type `{other}`"))?;
            let obj = v
                .as_object()
                .ok_or_else(|| format!("field `{path}`: expected an object, got {}", short(v)))?;
            encode_object(obj, &fields, out, &format!("{path}."))
        }
    }
}

fn encode_field(v: &Value, f: &FieldLayout, out: &mut [u8], path: &str) -> Result<(), String> {
    let (base, count) = split_type(&f.c_type);
    let Some(count) = count else {
        return encode_scalar(v, base, out, path);
    };
    if base == "uint8_t" && count >= BASE64_MIN_LEN {
        let s = v
            .as_str()
            .ok_or_else(|| format!("field `{path}`: expected a base64 string, got {}", short(v)))?;
        let bytes = base64_decode(s).ok_or_else(|| format!("field `{path}`: not valid base64"))?;
        if bytes.len() > out.len() {
            return Err(format!(
                "field `{path}`: {} bytes do not fit {}",
                bytes.len(),
                out.len()
            ));
        }
        out[..bytes.len()].copy_from_slice(&bytes);
        out[bytes.len()..].fill(0);
        return Ok(());
    }
    let items = v.as_array().ok_or_else(|| {
        format!(
            "field `{path}`: expected an array of {count}, got {}",
            short(v)
        )
    })?;
    if items.len() != count || count == 0 {
        return Err(format!(
            "field `{path}`: expected {count} elements, got {}",
            items.len()
        ));
    }
    let width = f.size / count;
    for (i, (item, chunk)) in items.iter().zip(out.chunks_exact_mut(width)).enumerate() {
        encode_scalar(item, base, chunk, &format!("{path}[{i}]"))?;
    }
    Ok(())
}

fn encode_object(
    obj: &Map<String, Value>,
    fields: &[FieldLayout],
    out: &mut [u8],
    prefix: &str,
) -> Result<(), String> {
    if let Some(k) = obj
        .keys()
        .find(|k| !k.starts_with("_pad") && !fields.iter().any(|f| f.name == k.as_str()))
    {
        return Err(format!("unknown field `{prefix}{k}`"));
    }
    for f in fields {
        let slot = out
            .get_mut(f.offset..f.offset + f.size)
            .ok_or_else(|| format!("field `{prefix}{}` lies outside the payload", f.name))?;
        if f.name.starts_with("_pad") {
            slot.fill(0);
            continue;
        }
        let v = obj
            .get(f.name)
            .ok_or_else(|| format!("missing field `{prefix}{}`", f.name))?;
        encode_field(v, f, slot, &format!("{prefix}{}", f.name))?;
    }
    Ok(())
}

/// Encodes one JSON object (as `decode_fields` makes it) into a payload of `size` bytes laid out
/// by `fields`: every field must be present with the right type and range, no other key is
/// allowed, padding is zero. The inverse of `decode_fields` for every value it produces
/// (non-finite floats come back as NaN).
pub fn encode_fields(
    obj: &Map<String, Value>,
    fields: &[FieldLayout],
    size: usize,
) -> Result<Vec<u8>, String> {
    let mut out = vec![0u8; size];
    encode_object(obj, fields, &mut out, "")?;
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// JSON Schema and the flat binary layout, for self-describing recordings.

fn scalar_schema(base: &str) -> Value {
    if let Some((lo, hi)) = int_range(base) {
        let n = |x: i128| {
            if x < 0 {
                Value::from(x as i64)
            } else {
                Value::from(x as u64)
            }
        };
        return serde_json::json!({ "type": "integer", "minimum": n(lo), "maximum": n(hi) });
    }
    match base {
        "float" | "double" => serde_json::json!({
            "type": ["number", "null"],
            "description": format!("C {base}; null stands for NaN or ±infinity (JSON has no such numbers)")
        }),
        other => match nested(other) {
            Some(fields) => object_schema(&fields),
            None => serde_json::json!({}),
        },
    }
}

fn field_schema(f: &FieldLayout) -> Value {
    let (base, count) = split_type(&f.c_type);
    match count {
        None => scalar_schema(base),
        Some(n) if base == "uint8_t" && n >= BASE64_MIN_LEN => serde_json::json!({
            "type": "string",
            "contentEncoding": "base64",
            "description": format!("uint8_t[{n}] as base64; bytes after the last non-zero one are left out (they are zero)")
        }),
        Some(n) => {
            serde_json::json!({ "type": "array", "items": scalar_schema(base), "minItems": n, "maxItems": n })
        }
    }
}

/// A JSON Schema (draft 2020-12) `object` for a payload laid out by `fields` (padding left out).
pub fn object_schema(fields: &[FieldLayout]) -> Value {
    let fields: Vec<&FieldLayout> = fields
        .iter()
        .filter(|f| !f.name.starts_with("_pad"))
        .collect();
    let properties: Map<String, Value> = fields
        .iter()
        .map(|f| (f.name.to_string(), field_schema(f)))
        .collect();
    let required: Vec<Value> = fields.iter().map(|f| Value::from(f.name)).collect();
    serde_json::json!({ "type": "object", "properties": properties, "required": required, "additionalProperties": false })
}

/// The layout flattened to leaf fields (`stamp.data_time_us` at 0, …), padding included: what a
/// reader needs to rebuild the little-endian bytes.
pub fn flat_layout(fields: &[FieldLayout]) -> Vec<(String, usize, usize, String)> {
    let mut out = vec![];
    for f in fields {
        match nested(&f.c_type) {
            Some(inner) => {
                for (n, o, s, t) in flat_layout(&inner) {
                    out.push((format!("{}.{n}", f.name), f.offset + o, s, t));
                }
            }
            None => out.push((f.name.to_string(), f.offset, f.size, f.c_type.clone())),
        }
    }
    out
}

/// `flat_layout` as compact text: `name:offset:size:c_type` separated by `;`.
pub fn flat_layout_text(fields: &[FieldLayout]) -> String {
    flat_layout(fields)
        .iter()
        .map(|(n, o, s, t)| format!("{n}:{o}:{s}:{t}"))
        .collect::<Vec<_>>()
        .join(";")
}

// ---------------------------------------------------------------------------------------------
// Arrays of payloads (the events of a batch) as columns: one JSON array per field.

/// Decodes `bytes`, a packed array of elements of `size` bytes laid out by `fields`, into one
/// array per field (padding left out).
pub fn decode_columns(bytes: &[u8], size: usize, fields: &[FieldLayout]) -> Map<String, Value> {
    fields
        .iter()
        .filter(|f| !f.name.starts_with("_pad") && f.offset + f.size <= size)
        .map(|f| {
            (
                f.name.to_string(),
                Value::Array(bytes.chunks_exact(size).map(|e| field(e, f)).collect()),
            )
        })
        .collect()
}

/// The inverse of `decode_columns`: every field's column must be there, all of one length.
/// Returns the packed elements and their number.
pub fn encode_columns(
    obj: &Map<String, Value>,
    size: usize,
    fields: &[FieldLayout],
) -> Result<(Vec<u8>, usize), String> {
    let real: Vec<&FieldLayout> = fields
        .iter()
        .filter(|f| !f.name.starts_with("_pad"))
        .collect();
    if let Some(k) = obj
        .keys()
        .find(|k| !real.iter().any(|f| f.name == k.as_str()))
    {
        return Err(format!("unknown column `{k}`"));
    }
    let mut columns = vec![];
    for f in &real {
        let col = obj
            .get(f.name)
            .and_then(Value::as_array)
            .ok_or_else(|| format!("missing column `{}` (an array)", f.name))?;
        columns.push((*f, col));
    }
    let n = columns.first().map_or(0, |(_, c)| c.len());
    if let Some((f, c)) = columns.iter().find(|(_, c)| c.len() != n) {
        return Err(format!(
            "column `{}` has {} elements, `{}` has {n}",
            f.name,
            c.len(),
            real[0].name
        ));
    }
    let mut out = vec![0u8; n * size];
    for (f, col) in columns {
        for (i, (v, e)) in col.iter().zip(out.chunks_exact_mut(size)).enumerate() {
            let slot = e
                .get_mut(f.offset..f.offset + f.size)
                .ok_or_else(|| format!("column `{}` lies outside the element", f.name))?;
            encode_field(v, f, slot, &format!("{}[{i}]", f.name))?;
        }
    }
    Ok((out, n))
}

/// A JSON Schema for `decode_columns`' output.
pub fn columns_schema(fields: &[FieldLayout]) -> Value {
    let fields: Vec<&FieldLayout> = fields
        .iter()
        .filter(|f| !f.name.starts_with("_pad"))
        .collect();
    let properties: Map<String, Value> = fields
        .iter()
        .map(|f| {
            (
                f.name.to_string(),
                serde_json::json!({ "type": "array", "items": field_schema(f) }),
            )
        })
        .collect();
    let required: Vec<Value> = fields.iter().map(|f| Value::from(f.name)).collect();
    serde_json::json!({ "type": "object", "properties": properties, "required": required, "additionalProperties": false })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::{RobotState, TrackSample};

    #[test]
    fn decodes_scalars_arrays_and_nested_stamps() {
        let s = TrackSample {
            stamp: Stamp {
                data_time_us: -5,
                publish_time_ns: 7,
            },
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
        let r = RobotState {
            q: [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.5],
            ..Default::default()
        };
        assert_eq!(Value::Object(decode(&r))["q"][6], 6.5);
    }

    #[test]
    fn base64_follows_rfc_4648() {
        for (raw, text) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64_encode(raw.as_bytes()), text);
            assert_eq!(base64_decode(text).as_deref(), Some(raw.as_bytes()));
        }
        assert_eq!(base64_decode("Zm9vYmFy").as_deref(), Some(&b"foobar"[..]));
        assert!(base64_decode("Zm9v!").is_none());
        assert!(base64_decode("Z").is_none());
        let all: Vec<u8> = (0..=255).collect();
        assert_eq!(base64_decode(&base64_encode(&all)), Some(all));
    }

    #[test]
    fn encode_is_the_inverse_of_decode() {
        let s = TrackSample {
            stamp: Stamp {
                data_time_us: -5,
                publish_time_ns: u64::MAX,
            },
            sequence: 3,
            x_px: f32::NAN,
            y_px: 1.5,
            ..Default::default()
        };
        let j = decode(&s);
        assert!(j["x_px"].is_null());
        let bytes =
            encode_fields(&j, &TrackSample::fields(), size_of::<TrackSample>()).expect("fits");
        assert_eq!(bytes.len(), size_of::<TrackSample>());
        // SAFETY: the length is checked and any bytes make a valid `TrackSample`.
        let back: TrackSample = unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast()) };
        assert!(back.x_px.is_nan());
        assert_eq!(
            TrackSample { x_px: 0.0, ..back },
            TrackSample { x_px: 0.0, ..s }
        );
        // Columns: one array per field, all of one length.
        let fields = ipc_schema::Event::fields();
        let events = [
            ipc_schema::Event {
                t_us: 1,
                x: 2,
                y: 3,
                polarity: 1,
                _pad: [0; 3],
            },
            ipc_schema::Event {
                t_us: -9,
                x: 0,
                y: 719,
                polarity: 0,
                _pad: [0; 3],
            },
        ];
        // SAFETY: `Event` is `#[repr(C)]` with explicit padding: every byte is initialised.
        let raw = unsafe {
            std::slice::from_raw_parts(events.as_ptr().cast::<u8>(), size_of_val(&events))
        };
        let cols = decode_columns(raw, size_of::<ipc_schema::Event>(), &fields);
        assert_eq!(
            Value::Object(cols.clone()),
            serde_json::json!({ "t_us": [1, -9], "x": [2, 0], "y": [3, 719], "polarity": [1, 0] })
        );
        assert_eq!(
            encode_columns(&cols, size_of::<ipc_schema::Event>(), &fields).expect("fits"),
            (raw.to_vec(), 2)
        );
        let mut short = cols.clone();
        short.insert("y".into(), serde_json::json!([3]));
        assert!(
            encode_columns(&short, size_of::<ipc_schema::Event>(), &fields)
                .expect_err("ragged")
                .contains("column `y`")
        );
    }
}
