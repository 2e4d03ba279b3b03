//! The log's messages as protobuf: the Foxglove well-known schemas the log uses ([`foxglove`])
//! and the project's own ([`fulcrum`](mod@fulcrum)), compiled from `proto/` at build time, and
//! the file descriptor set that every channel of a log carries as its schema, as MCAP's protobuf
//! profile asks (<https://mcap.dev/spec/registry#protobuf>), so that any reader decodes a log
//! without this crate. [`to_json`] turns any message of a log back into a JSON value by that
//! descriptor set, for the readers that see a log as columns ([`crate::record::read_topics`]).

#![allow(missing_docs, unused_qualifications, clippy::all)]

/// Foxglove's well-known schemas (`foxglove.PoseInFrame`, `foxglove.SceneUpdate`, ...).
pub mod foxglove {
    include!(concat!(env!("OUT_DIR"), "/foxglove.rs"));
}

/// The project's messages (`fulcrum.JointState`, `fulcrum.OperatingState`, ...).
pub mod fulcrum {
    include!(concat!(env!("OUT_DIR"), "/fulcrum.rs"));
}

use prost_reflect::{DescriptorPool, DynamicMessage, ReflectMessage, Value};

/// The encoded `google.protobuf.FileDescriptorSet` of every message above and what they import:
/// the schema data of each of a log's channels.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/schemas.bin"));

/// Why a message could not be read back.
#[derive(Debug, thiserror::Error)]
pub enum SchemaError {
    /// The channel's schema is not a file descriptor set.
    #[error("the schema {name} is not a protobuf file descriptor set: {why}")]
    Descriptor {
        /// The schema's name.
        name: String,
        /// Why.
        why: String,
    },
    /// The descriptor set has no message of the schema's name.
    #[error("the schema's descriptor set has no message {0}")]
    NoMessage(String),
    /// The message's bytes do not decode as its schema.
    #[error("a {name} message does not decode: {why}")]
    Decode {
        /// The schema's name.
        name: String,
        /// Why.
        why: String,
    },
}

/// A decoder of the messages of one schema, from the schema record's name and data.
#[derive(Clone, Debug)]
pub struct Decoder {
    descriptor: prost_reflect::MessageDescriptor,
}

impl Decoder {
    /// The decoder of the message `name` (full name: `foxglove.PoseInFrame`) described by the
    /// encoded file descriptor set `data`.
    pub fn new(name: &str, data: &[u8]) -> Result<Self, SchemaError> {
        let pool = DescriptorPool::decode(data)
            .map_err(|e| SchemaError::Descriptor { name: name.to_string(), why: e.to_string() })?;
        let descriptor = pool.get_message_by_name(name).ok_or_else(|| SchemaError::NoMessage(name.to_string()))?;
        Ok(Self { descriptor })
    }

    /// One message as JSON: every field of its schema by its protobuf name, set or not (an unset
    /// field is its default), nested messages as objects, enums by their value's name, bytes as
    /// base64 text, 64-bit integers as numbers, and a NaN or infinite number as `null` (JSON has
    /// none; the column readers read `null` as NaN).
    pub fn to_json(&self, bytes: &[u8]) -> Result<serde_json::Value, SchemaError> {
        let m = DynamicMessage::decode(self.descriptor.clone(), bytes)
            .map_err(|e| SchemaError::Decode { name: self.descriptor.full_name().to_string(), why: e.to_string() })?;
        Ok(to_json(&m))
    }
}

/// [`Decoder::to_json`] of a decoded message.
pub fn to_json(m: &DynamicMessage) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for field in m.descriptor().fields() {
        let value = m.get_field(&field);
        let kind = field.kind();
        out.insert(field.name().to_string(), value_json(&value, &kind));
    }
    serde_json::Value::Object(out)
}

fn value_json(v: &Value, kind: &prost_reflect::Kind) -> serde_json::Value {
    use base64::Engine as _;
    use serde_json::Value as J;
    let number = |x: f64| serde_json::Number::from_f64(x).map_or(J::Null, J::Number);
    match v {
        Value::Bool(b) => J::Bool(*b),
        Value::I32(x) => J::from(*x),
        Value::I64(x) => J::from(*x),
        Value::U32(x) => J::from(*x),
        Value::U64(x) => J::from(*x),
        Value::F32(x) => number(f64::from(*x)),
        Value::F64(x) => number(*x),
        Value::String(s) => J::String(s.clone()),
        Value::Bytes(b) => J::String(base64::engine::general_purpose::STANDARD.encode(b)),
        Value::EnumNumber(n) => match kind.as_enum().and_then(|e| e.get_value(*n)) {
            Some(e) => J::String(e.name().to_string()),
            None => J::from(*n),
        },
        Value::Message(m) => to_json(m),
        Value::List(items) => J::Array(items.iter().map(|x| value_json(x, kind)).collect()),
        Value::Map(map) => J::Object(
            map.iter()
                .map(|(k, x)| {
                    let key = match k {
                        prost_reflect::MapKey::String(s) => s.clone(),
                        other => format!("{other:?}"),
                    };
                    (key, value_json(x, &value_kind(kind)))
                })
                .collect(),
        ),
    }
}

/// The kind of a map field's values.
fn value_kind(kind: &prost_reflect::Kind) -> prost_reflect::Kind {
    match kind.as_message() {
        Some(entry) if entry.is_map_entry() => entry.map_entry_value_field().kind(),
        _ => kind.clone(),
    }
}

/// A timestamp of nanoseconds since the epoch, as `google.protobuf.Timestamp`.
pub fn timestamp(ns: u64) -> prost_types::Timestamp {
    prost_types::Timestamp { seconds: (ns / 1_000_000_000) as i64, nanos: (ns % 1_000_000_000) as i32 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message as _;

    #[test]
    fn every_message_of_both_files_is_in_the_descriptor_set() {
        let pool = DescriptorPool::decode(FILE_DESCRIPTOR_SET).unwrap();
        for name in [
            "foxglove.PoseInFrame",
            "foxglove.Log",
            "foxglove.FrameTransforms",
            "foxglove.SceneUpdate",
            "foxglove.RawImage",
            "fulcrum.JointState",
            "fulcrum.OperatingState",
            "fulcrum.TwistStamped",
            "fulcrum.WrenchStamped",
            "fulcrum.TactileArray",
        ] {
            assert!(pool.get_message_by_name(name).is_some(), "{name}");
        }
    }

    #[test]
    fn a_message_reads_back_as_json_with_every_field_nan_as_null_and_enums_by_name() {
        let js = fulcrum::JointState {
            header: Some(fulcrum::Header { stamp: Some(timestamp(1_500_000_000)), frame_id: "slave".into() }),
            name: vec!["l0".into(), "l1".into()],
            position: vec![0.25, f64::NAN],
            velocity: vec![],
            effort: vec![],
        };
        let v = Decoder::new("fulcrum.JointState", FILE_DESCRIPTOR_SET).unwrap().to_json(&js.encode_to_vec()).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"header": {"stamp": {"seconds": 1, "nanos": 500_000_000}, "frame_id": "slave"},
                "name": ["l0", "l1"], "position": [0.25, null], "velocity": [], "effort": []})
        );
        let st =
            fulcrum::OperatingState { state: fulcrum::operating_state::State::Enabled as i32, ..Default::default() };
        let v =
            Decoder::new("fulcrum.OperatingState", FILE_DESCRIPTOR_SET).unwrap().to_json(&st.encode_to_vec()).unwrap();
        assert_eq!(v["state"], "ENABLED");
        assert_eq!(v["is_homed"], false);
        // An unset message field reads as its default: every field is there.
        assert_eq!(v["stamp"], serde_json::json!({"seconds": 0, "nanos": 0}));
    }

    #[test]
    fn a_bad_schema_or_message_is_refused_naming_it() {
        let e = Decoder::new("fulcrum.Nothing", FILE_DESCRIPTOR_SET).unwrap_err().to_string();
        assert!(e.contains("fulcrum.Nothing"), "{e}");
        let e = Decoder::new("fulcrum.JointState", b"\xff\xff").unwrap_err().to_string();
        assert!(e.contains("fulcrum.JointState"), "{e}");
        let d = Decoder::new("fulcrum.JointState", FILE_DESCRIPTOR_SET).unwrap();
        let e = d.to_json(b"\x1a\xff").unwrap_err().to_string();
        assert!(e.contains("fulcrum.JointState"), "{e}");
    }
}
