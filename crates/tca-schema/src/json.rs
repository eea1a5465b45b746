//! The JSON encoding of [`State`] and [`Metrics`], as `--encoding json`
//! writes it: field names as in the `.proto` files, integers as JSON
//! numbers, `bytes` as base64 strings (see the JSON Schemas in
//! `schemas/json/`).
//!
//! Encoding appends to a caller's buffer and allocates nothing once the
//! buffer is large enough, so a recorder can use it per step.

use std::io::Write;

use serde_json::Value;

use crate::{Checkpoint, Metrics, State, base64};

/// A JSON message that does not match its schema.
#[derive(Debug, thiserror::Error)]
pub enum JsonError {
    /// Not JSON at all.
    #[error("invalid JSON: {0}")]
    Syntax(#[from] serde_json::Error),
    /// A required field missing or of the wrong type.
    #[error("field `{0}` missing or not of the schema's type")]
    Field(&'static str),
    /// A `bytes` field that is not base64.
    #[error("field `{field}`: {source}")]
    Base64 {
        /// The field.
        field: &'static str,
        /// What was wrong.
        source: base64::Base64Error,
    },
}

/// Appends the JSON encoding of `s` to `out`.
pub fn encode_state(s: &State, out: &mut Vec<u8>) {
    // Writing into a Vec cannot fail.
    let _ = write!(
        out,
        r#"{{"step":{},"cells":{},"first_position":{},"gap":["#,
        s.step, s.cells, s.first_position
    );
    for (i, g) in s.gap.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        let _ = write!(out, "{g}");
    }
    out.extend_from_slice(br#"],"speed":""#);
    base64::encode_base64(&s.speed, out);
    out.push(b'"');
    // Ring messages stay exactly those of schema version 1.
    if s.open {
        let _ = write!(
            out,
            r#","open":true,"next_id":{},"exit_speed":""#,
            s.next_id
        );
        base64::encode_base64(&s.exit_speed, out);
        out.push(b'"');
    }
    // Version 5: only models with brake lights write them.
    if !s.brake.is_empty() {
        out.extend_from_slice(br#","brake":""#);
        base64::encode_base64(&s.brake, out);
        out.push(b'"');
    }
    // Version 6: only rings of several road lanes write them.
    if !s.lane.is_empty() {
        out.extend_from_slice(br#","lane":""#);
        base64::encode_base64(&s.lane, out);
        out.push(b'"');
    }
    // Version 7: only open roads of several road lanes write them, even
    // while no vehicle is on the road.
    if s.view().is_open_lanes() {
        for (field, list) in [("id", &s.id), ("lane_next_id", &s.lane_next_id)] {
            let _ = write!(out, r#","{field}":"#);
            numbers(list, out);
        }
        out.extend_from_slice(br#","exit_lane":""#);
        base64::encode_base64(&s.exit_lane, out);
        out.extend_from_slice(br#"","exit_id":"#);
        numbers(&s.exit_id, out);
    }
    out.push(b'}');
}

/// Appends `list` as a JSON array of numbers.
fn numbers(list: &[u64], out: &mut Vec<u8>) {
    out.push(b'[');
    for (i, n) in list.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        let _ = write!(out, "{n}");
    }
    out.push(b']');
}

/// Appends the JSON encoding of `m` to `out`.
pub fn encode_metrics(m: &Metrics, out: &mut Vec<u8>) {
    let _ = write!(
        out,
        r#"{{"step":{},"density":{},"mean_speed":{},"flow":{},"stopped":{},"p":{},"p0":{},"vehicles":{},"warmup":{}}}"#,
        m.step,
        finite(m.density),
        finite(m.mean_speed),
        finite(m.flow),
        m.stopped,
        finite(m.p),
        finite(m.p0),
        m.vehicles,
        m.warmup
    );
}

/// Appends the JSON encoding of `c` to `out`.
pub fn encode_checkpoint(c: &Checkpoint, out: &mut Vec<u8>) {
    let _ = write!(
        out,
        r#"{{"step":{},"lanes":{},"streams":""#,
        c.step, c.lanes
    );
    base64::encode_base64(&c.streams, out);
    out.extend_from_slice(br#"","sequential":""#);
    base64::encode_base64(&c.sequential, out);
    out.push(b'"');
    // Version 6: roads of several road lanes only.
    if !c.lane_change.is_empty() || !c.road_lane_streams.is_empty() {
        out.extend_from_slice(br#","lane_change":""#);
        base64::encode_base64(&c.lane_change, out);
        out.push(b'"');
        for (name, list) in [
            ("road_lane_streams", &c.road_lane_streams),
            ("road_lane_first", &c.road_lane_first),
        ] {
            let _ = write!(out, r#","{name}":["#);
            for (i, n) in list.iter().enumerate() {
                if i > 0 {
                    out.push(b',');
                }
                let _ = write!(out, "{n}");
            }
            out.push(b']');
        }
    }
    out.push(b'}');
}

/// Parses a JSON-encoded [`Checkpoint`].
pub fn decode_checkpoint(bytes: &[u8]) -> Result<Checkpoint, JsonError> {
    let v: Value = serde_json::from_slice(bytes)?;
    let mut c = Checkpoint {
        step: uint(&v, "step")?,
        lanes: uint32(&v, "lanes")?,
        ..Checkpoint::default()
    };
    for (field, out) in [
        ("streams", &mut c.streams),
        ("sequential", &mut c.sequential),
    ] {
        bytes_field(&v, field, out)?;
    }
    optional_bytes_field(&v, "lane_change", &mut c.lane_change)?;
    for (field, out) in [
        ("road_lane_streams", &mut c.road_lane_streams),
        ("road_lane_first", &mut c.road_lane_first),
    ] {
        optional_list(&v, field, out, as_u32)?;
    }
    Ok(c)
}

/// JSON has no NaN or infinity; the metrics never produce them, and a bad
/// value must not make the whole message unreadable.
fn finite(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

fn uint(v: &Value, field: &'static str) -> Result<u64, JsonError> {
    v.get(field)
        .and_then(Value::as_u64)
        .ok_or(JsonError::Field(field))
}

fn uint32(v: &Value, field: &'static str) -> Result<u32, JsonError> {
    u32::try_from(uint(v, field)?).map_err(|_| JsonError::Field(field))
}

fn float(v: &Value, field: &'static str) -> Result<f64, JsonError> {
    v.get(field)
        .and_then(Value::as_f64)
        .ok_or(JsonError::Field(field))
}

/// `n` as a u32; `None` when it is not a whole number in range.
fn as_u32(n: &Value) -> Option<u32> {
    n.as_u64().and_then(|n| u32::try_from(n).ok())
}

/// Decodes the base64 string `field` into `out`.
fn bytes_field(v: &Value, field: &'static str, out: &mut Vec<u8>) -> Result<(), JsonError> {
    let text = v
        .get(field)
        .and_then(Value::as_str)
        .ok_or(JsonError::Field(field))?;
    base64::decode_base64(text.as_bytes(), out)
        .map_err(|source| JsonError::Base64 { field, source })
}

/// [`bytes_field`] of a field later versions added: absent or null leaves `out`
/// empty, as older writers meant.
fn optional_bytes_field(
    v: &Value,
    field: &'static str,
    out: &mut Vec<u8>,
) -> Result<(), JsonError> {
    out.clear();
    match v.get(field) {
        None | Some(Value::Null) => Ok(()),
        Some(_) => bytes_field(v, field, out),
    }
}

/// The array `field` into `out` (cleared first), each item by `item`;
/// absent or null leaves `out` empty.
fn optional_list<T>(
    v: &Value,
    field: &'static str,
    out: &mut Vec<T>,
    item: fn(&Value) -> Option<T>,
) -> Result<(), JsonError> {
    out.clear();
    if let Some(items) = v.get(field).filter(|t| !t.is_null()) {
        for n in items.as_array().ok_or(JsonError::Field(field))? {
            out.push(item(n).ok_or(JsonError::Field(field))?);
        }
    }
    Ok(())
}

/// Parses a JSON-encoded [`State`].
pub fn decode_state(bytes: &[u8]) -> Result<State, JsonError> {
    let mut s = State::default();
    decode_state_into(bytes, &mut s)?;
    Ok(s)
}

/// Parses a JSON-encoded [`State`] into `out`, reusing its buffers. On an
/// error `out` holds no meaningful state.
pub fn decode_state_into(bytes: &[u8], out: &mut State) -> Result<(), JsonError> {
    let v: Value = serde_json::from_slice(bytes)?;
    out.gap.clear();
    for g in v
        .get("gap")
        .and_then(Value::as_array)
        .ok_or(JsonError::Field("gap"))?
    {
        out.gap.push(as_u32(g).ok_or(JsonError::Field("gap"))?);
    }
    bytes_field(&v, "speed", &mut out.speed)?;
    // Version 2 fields: absent means a ring, as in version 1.
    out.open = match v.get("open") {
        None | Some(Value::Null) => false,
        Some(b) => b.as_bool().ok_or(JsonError::Field("open"))?,
    };
    out.next_id = match v.get("next_id") {
        None | Some(Value::Null) => 0,
        Some(_) => uint(&v, "next_id")?,
    };
    optional_bytes_field(&v, "exit_speed", &mut out.exit_speed)?;
    // Version 5: absent for models without brake lights; version 6:
    // absent with one road lane.
    for (field, buf) in [("brake", &mut out.brake), ("lane", &mut out.lane)] {
        optional_bytes_field(&v, field, buf)?;
    }
    // Version 7: open roads of several road lanes only.
    optional_bytes_field(&v, "exit_lane", &mut out.exit_lane)?;
    for (field, list) in [
        ("id", &mut out.id),
        ("lane_next_id", &mut out.lane_next_id),
        ("exit_id", &mut out.exit_id),
    ] {
        optional_list(&v, field, list, Value::as_u64)?;
    }
    out.step = uint(&v, "step")?;
    out.cells = uint32(&v, "cells")?;
    out.first_position = uint32(&v, "first_position")?;
    Ok(())
}

/// Parses a JSON-encoded [`Metrics`].
pub fn decode_metrics(bytes: &[u8]) -> Result<Metrics, JsonError> {
    let v: Value = serde_json::from_slice(bytes)?;
    Ok(Metrics {
        step: uint(&v, "step")?,
        density: float(&v, "density")?,
        mean_speed: float(&v, "mean_speed")?,
        flow: float(&v, "flow")?,
        stopped: uint32(&v, "stopped")?,
        p: float(&v, "p")?,
        p0: float(&v, "p0")?,
        vehicles: uint32(&v, "vehicles")?,
        warmup: v
            .get("warmup")
            .and_then(Value::as_bool)
            .ok_or(JsonError::Field("warmup"))?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Version 7: an open road of several road lanes with its identities.
    #[test]
    fn open_road_lane_state_round_trips() {
        let mut s = State::default();
        s.fill_open(9, 50, &[1, 4], &[1, 2], 0, &[3]);
        s.lane = vec![0, 1];
        s.id = vec![7, (1 << 48) + 2];
        s.lane_next_id = vec![8, (1 << 48) + 5];
        s.exit_lane = vec![1];
        s.exit_id = vec![(1 << 48) + 1];
        let mut out = Vec::new();
        encode_state(&s, &mut out);
        assert_eq!(decode_state(&out).unwrap(), s);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["id"], serde_json::json!([7, 281_474_976_710_658_u64]));
        assert_eq!(v["exit_lane"], "AQ==");
    }

    #[test]
    fn state_round_trips() {
        let mut s = State::default();
        s.fill_from_positions(u64::from(u32::MAX) + 7, 1000, &[999, 3, 10], &[5, 0, 255]);
        let mut out = Vec::new();
        encode_state(&s, &mut out);
        assert_eq!(decode_state(&out).unwrap(), s);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["speed"], "BQD/");
        assert_eq!(v["gap"], serde_json::json!([3, 6, 988]));
    }

    #[test]
    fn open_road_states_round_trip_and_rings_keep_version_1_bytes() {
        let mut s = State::default();
        s.fill_open(9, 100, &[0, 4, 97], &[0, 3, 2], 57, &[5]);
        assert_eq!(s.gap, vec![3, 92, 2]);
        assert_eq!((s.identity(0), s.identity(2)), (56, 54));
        let mut out = Vec::new();
        encode_state(&s, &mut out);
        assert_eq!(decode_state(&out).unwrap(), s);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(
            (&v["open"], &v["next_id"], &v["exit_speed"]),
            (
                &Value::Bool(true),
                &serde_json::json!(57),
                &serde_json::json!("BQ==")
            )
        );
        s.fill_from_positions(9, 100, &[0, 4], &[0, 3]);
        out.clear();
        encode_state(&s, &mut out);
        assert_eq!(
            std::str::from_utf8(&out).unwrap(),
            r#"{"step":9,"cells":100,"first_position":0,"gap":[3,95],"speed":"AAM="}"#
        );
    }

    #[test]
    fn metrics_round_trip_exactly() {
        let m = Metrics {
            step: 12,
            density: 0.2,
            mean_speed: 1.0 / 3.0,
            flow: 2.0 / 30.0,
            stopped: 17,
            p: 0.1 + 0.2,
            p0: 1e-9,
            vehicles: 20_000,
            warmup: true,
        };
        let mut out = Vec::new();
        encode_metrics(&m, &mut out);
        assert_eq!(decode_metrics(&out).unwrap(), m);
    }

    #[test]
    fn checkpoints_round_trip() {
        let c = Checkpoint {
            step: 1 << 40,
            lanes: 8,
            streams: (0..=255).collect(),
            sequential: vec![7; 32],
            ..Checkpoint::default()
        };
        let mut out = Vec::new();
        encode_checkpoint(&c, &mut out);
        assert_eq!(decode_checkpoint(&out).unwrap(), c);
        assert!(matches!(
            decode_checkpoint(br#"{"step":1,"lanes":8,"streams":"","sequential":"!"}"#),
            Err(JsonError::Base64 {
                field: "sequential",
                ..
            })
        ));
    }

    /// Version 6: a ring of several road lanes carries its road lanes in
    /// both messages, and a single-lane checkpoint keeps its bytes.
    #[test]
    fn road_lanes_round_trip() {
        let mut s = State::default();
        // Identity order: vehicles 1 and 2 share cell 3 in two road lanes.
        s.fill_from_positions(4, 10, &[7, 3, 3, 0], &[1, 2, 0, 5]);
        s.lane = vec![0, 0, 1, 1];
        assert_eq!(s.gap, vec![5, 9, 6, 6]);
        let mut out = Vec::new();
        encode_state(&s, &mut out);
        assert_eq!(decode_state(&out).unwrap(), s);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["lane"], "AAABAQ==");
        let mut c = Checkpoint {
            step: 3,
            lanes: 8,
            streams: vec![1; 512],
            sequential: vec![2; 64],
            ..Checkpoint::default()
        };
        out.clear();
        encode_checkpoint(&c, &mut out);
        assert!(!std::str::from_utf8(&out).unwrap().contains("lane_change"));
        c.lane_change = vec![9; 32];
        c.road_lane_streams = vec![1, 1];
        c.road_lane_first = vec![0, 4];
        out.clear();
        encode_checkpoint(&c, &mut out);
        assert_eq!(decode_checkpoint(&out).unwrap(), c);
        assert!(matches!(
            decode_checkpoint(
                br#"{"step":1,"lanes":8,"streams":"","sequential":"","road_lane_first":[-1]}"#
            ),
            Err(JsonError::Field("road_lane_first"))
        ));
    }

    #[test]
    fn wrong_fields_are_named() {
        let e = decode_state(br#"{"step":1,"cells":10,"first_position":0,"gap":[-1],"speed":""}"#);
        assert!(matches!(e, Err(JsonError::Field("gap"))));
        let e = decode_state(br#"{"step":1,"cells":10,"first_position":0,"gap":[],"speed":"!"}"#);
        assert!(matches!(e, Err(JsonError::Base64 { field: "speed", .. })));
        assert!(matches!(decode_metrics(b"{"), Err(JsonError::Syntax(_))));
    }
}
