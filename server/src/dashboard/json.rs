//! Protobuf messages as JSON in the canonical proto3 mapping (lowerCamelCase names, enums by
//! name, 64-bit integers as strings, `NaN`/`Infinity` as strings, `Any` unpacked with its
//! `@type`), read through the service's own descriptor set with prost-reflect: the JSON API
//! mirrors the gRPC resources field for field, with no second set of types to keep in step.

use std::sync::LazyLock;

use prost::Message;
use prost_reflect::{DescriptorPool, DynamicMessage, SerializeOptions};
use swarmgear_proto::FILE_DESCRIPTOR_SET;

use super::ApiError;

/// The descriptors of every message the service speaks (its imports included).
static POOL: LazyLock<Result<DescriptorPool, String>> = LazyLock::new(|| {
    DescriptorPool::decode(FILE_DESCRIPTOR_SET).map_err(|e| format!("the service's descriptor set: {e}"))
});

/// Every field, defaults included, so a page never has to guess a missing one.
const OPTIONS: SerializeOptions = SerializeOptions::new().skip_default_fields(false);

/// `message` (of protobuf type `full_name`, e.g. `swarmgear.v1.Study`) as JSON.
pub fn to_json<M: Message>(full_name: &str, message: &M) -> Result<serde_json::Value, ApiError> {
    encoded_to_json(full_name, &message.encode_to_vec())
}

/// The encoded message `bytes` of type `full_name` as JSON.
pub fn encoded_to_json(full_name: &str, bytes: &[u8]) -> Result<serde_json::Value, ApiError> {
    let pool = POOL.as_ref().map_err(|e| ApiError::internal(e.clone()))?;
    let descriptor = pool
        .get_message_by_name(full_name)
        .ok_or_else(|| ApiError::internal(format!("no message type {full_name} in the descriptor set")))?;
    let message = DynamicMessage::decode(descriptor, bytes)
        .map_err(|e| ApiError::internal(format!("decoding a stored {full_name}: {e}")))?;
    message
        .serialize_with_options(serde_json::value::Serializer, &OPTIONS)
        .map_err(|e| ApiError::internal(format!("{full_name} as JSON: {e}")))
}

#[cfg(test)]
mod tests {
    use swarmgear_proto::v1;

    use super::*;

    #[test]
    fn a_study_becomes_canonical_proto3_json() {
        let study = v1::Study {
            name: "studies/abc".into(),
            display_name: "<script>alert(1)</script>".into(),
            evaluations: 12,
            best_objective: Some(f64::INFINITY),
            kind: v1::StudyKind::Formation as i32,
            ..Default::default()
        };
        let json = to_json("swarmgear.v1.Study", &study).expect("a Study converts");
        assert_eq!(json["name"], "studies/abc");
        assert_eq!(json["displayName"], "<script>alert(1)</script>");
        // 64-bit integers are strings and non-finite doubles named, as proto3 JSON says.
        assert_eq!(json["evaluations"], "12");
        assert_eq!(json["bestObjective"], "Infinity");
        assert_eq!(json["kind"], "STUDY_KIND_FORMATION");
        // Defaults are present.
        assert_eq!(json["resumed"], 0);
    }

    #[test]
    fn an_unknown_type_is_an_internal_error_not_a_panic() {
        let err = encoded_to_json("swarmgear.v1.NoSuchThing", &[]).expect_err("unknown type");
        assert_eq!(err.status, axum::http::StatusCode::INTERNAL_SERVER_ERROR);
        let err = encoded_to_json("swarmgear.v1.Study", &[0xff, 0xff]).expect_err("bad bytes");
        assert!(err.message.contains("decoding"), "{}", err.message);
    }
}
