//! What the recording and Foxglove live say about their JSON channels (`/telemetry`,
//! `/transitions`, `/events`): their JSON Schemas, and a transition as JSON.

use crate::core::supervisor::Transition;

/// The JSON Schemas of the three channels.
#[derive(Clone)]
pub struct Schemas {
    pub(crate) telemetry: String,
    pub(crate) transition: String,
    pub(crate) event: String,
}

impl Schemas {
    /// The schemas of `doc`'s components (the gateway passes the HTTP API's OpenAPI
    /// document, so a recording and the API describe a tick alike).
    pub fn of_api_document(doc: &serde_json::Value) -> Self {
        let defs =
            doc["components"]["schemas"].to_string().replace("#/components/schemas/", "#/$defs/");
        let defs: serde_json::Value = serde_json::from_str(&defs).unwrap_or_default();
        let schema = |name: &str| {
            serde_json::json!({
                "$schema": "https://json-schema.org/draft/2020-12/schema",
                "$ref": format!("#/$defs/{name}"),
                "$defs": defs,
            })
            .to_string()
        };
        Schemas {
            telemetry: schema("StateReport"),
            transition: schema("Transition"),
            event: schema("ServiceEvent"),
        }
    }
}

/// A transition as JSON, its back-end fault included.
pub(crate) fn transition_json(t: &Transition) -> Vec<u8> {
    let mut v = serde_json::to_value(t).unwrap_or_default();
    v["fault"] = serde_json::to_value(t.fault.map(|f| format!("{f:?}"))).unwrap_or_default();
    serde_json::to_vec(&v).unwrap_or_default()
}
