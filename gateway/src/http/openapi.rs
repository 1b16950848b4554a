//! The OpenAPI document as served: what utoipa generates from the handlers and types, with
//! the three things it cannot say. Each variant of an internally tagged request enum becomes
//! one closed object with its `kind` (an `allOf` of a closed object and `kind` admits no
//! value); the answers of the browser door in front of every route (`http_guard`) are
//! declared; the bearer scheme is declared, on the operations that ask for it, exactly when
//! a token is configured. `POST /v1/trajectories` links to the trajectory it created.

use serde_json::{Map, Value, json};

/// The served document of `generated`, for a gateway with or without a token.
pub fn document(generated: &utoipa::openapi::OpenApi, token_required: bool) -> Value {
    let mut doc = serde_json::to_value(generated).unwrap_or_default();
    close_tagged_variants(&mut doc, "TrajectoryRequest", "kind");
    let error = json!({"content": {"application/json": {"schema":
        {"$ref": "#/components/schemas/ErrorBody"}}}});
    let answer = |description: &str| {
        let mut a = error.clone();
        a["description"] = description.into();
        a
    };
    if let Some(paths) = doc.get_mut("paths").and_then(Value::as_object_mut) {
        for item in paths.values_mut().filter_map(Value::as_object_mut) {
            for (method, op) in item.iter_mut() {
                let secured = op.get("security").is_some();
                let responses = &mut op["responses"];
                responses["421"] = answer("The Host header names neither us nor an allowed host");
                if method != "get" {
                    responses["403"] = answer("A browser Origin that is not allowed");
                    responses["415"] = answer(
                        "Neither a JSON content type nor an X-UGV-Client header (a form POST)",
                    );
                }
                if !token_required {
                    let op = op.as_object_mut().expect("an operation is an object");
                    op.remove("security");
                    op["responses"].as_object_mut().map(|r| r.remove("401"));
                } else if secured {
                    responses["401"] = answer("No bearer token, or the wrong one");
                }
            }
        }
    }
    if token_required {
        doc["components"]["securitySchemes"] =
            json!({"bearer": {"type": "http", "scheme": "bearer"}});
    }
    if let Some(created) = doc.pointer_mut("/paths/~1v1~1trajectories/post/responses/201") {
        created["links"] = json!({
            "current": {"operationId": "current",
                "description": "The trajectory just created (or the active one it queued behind)"},
            "stop": {"operationId": "stop", "description": "Stop it"},
        });
    }
    doc
}

/// Rewrites each `allOf: [{$ref: X}, {kind…}]` variant of schema `name` into X's object with
/// the tag property added.
fn close_tagged_variants(doc: &mut Value, name: &str, tag: &str) {
    let schemas = doc["components"]["schemas"].clone();
    let Some(variants) =
        doc.pointer_mut(&format!("/components/schemas/{name}/oneOf")).and_then(Value::as_array_mut)
    else {
        return;
    };
    for variant in variants.iter_mut() {
        let parts = variant["allOf"].as_array().cloned().unwrap_or_default();
        let target =
            parts.iter().find_map(|p| p["$ref"].as_str()).and_then(|r| r.rsplit('/').next());
        let tagged = parts.iter().find(|p| p["properties"].get(tag).is_some());
        let (Some(target), Some(tagged)) = (target, tagged) else { continue };
        let mut object = schemas[target].clone();
        let properties =
            object["properties"].as_object_mut().map(std::mem::take).unwrap_or_default();
        let mut merged = Map::from_iter([(tag.to_string(), tagged["properties"][tag].clone())]);
        merged.extend(properties);
        object["properties"] = Value::Object(merged);
        let mut required = vec![Value::from(tag)];
        required.extend(object["required"].as_array().cloned().unwrap_or_default());
        object["required"] = Value::Array(required);
        if let Some(d) = variant.get("description") {
            object["description"] = d.clone();
        }
        *variant = object;
    }
}
