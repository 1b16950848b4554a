//! `/openapi.json` checked by tools nobody here wrote: openapi-spec-validator passes it, the
//! shipped example requests validate against its schema (and fail with an unknown field or
//! without `kind`), the bearer scheme is declared on exactly the operations that ask for the
//! token, and schemathesis, with every check, its stateful links and a fixed seed, finds
//! nothing, with and without a token.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::process::Command;

use common::*;

const NO_ZENOH: (&str, &str) = ("[zenoh]\nenabled = true", "[zenoh]\nenabled = false");
const TOKEN: &str = "correct-horse-battery-staple";
const WITH_TOKEN: (&str, &str) =
    ("# token = \"at-least-16-characters\"", "token = \"correct-horse-battery-staple\"");

/// The operations that ask for the token, as `METHOD path`.
const SECURED: [&str; 10] = [
    "post /v1/trajectories",
    "post /v1/identify",
    "delete /v1/trajectories/current",
    "post /v1/arm",
    "post /v1/disarm",
    "post /v1/estop",
    "post /v1/reset",
    "post /v1/operator/heartbeat",
    "patch /v1/params",
    "get /v1/teleop",
];

fn operations(doc: &serde_json::Value) -> Vec<(String, serde_json::Value)> {
    let paths = doc["paths"].as_object().unwrap();
    paths
        .iter()
        .flat_map(|(p, item)| {
            item.as_object().unwrap().iter().map(move |(m, op)| (format!("{m} {p}"), op.clone()))
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn the_document_passes_the_validator_and_the_examples_validate_against_it() {
    let gw = Gateway::start("openapi-doc", &[NO_ZENOH]);
    let doc = get_json(&gw, "/openapi.json").await;
    assert!(doc["components"].get("securitySchemes").is_none(), "no token, no scheme");
    assert!(operations(&doc).iter().all(|(_, op)| op.get("security").is_none()));
    assert!(doc["components"]["schemas"].get("SubmitMode").is_some());
    let dir = temp_dir("openapi-doc");
    let file = dir.join("openapi.json");
    std::fs::write(&file, doc.to_string()).unwrap();
    let spiral = dir.join("spiral.json");
    std::fs::write(
        &spiral,
        r#"{"kind": "primitive", "shape": "spiral", "reading": "S3", "duration_s": 120}"#,
    )
    .unwrap();
    let mut examples: Vec<_> = std::fs::read_dir(workspace().join("configs/paths"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    examples.sort();
    assert!(examples.len() >= 3, "{examples:?}");
    let out = Command::new(python())
        .arg(workspace().join("tests/api/check_openapi.py"))
        .arg(&file)
        .args(&examples)
        .arg(&spiral)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    println!("{said}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "check_openapi.py failed");
    assert_eq!(said.matches(": valid (and invalid").count(), examples.len() + 1, "{said}");

    // With a token: the bearer scheme, on exactly the operations that check it, with a 401.
    let gw = Gateway::start("openapi-token", &[NO_ZENOH, WITH_TOKEN]);
    let doc = get_json(&gw, "/openapi.json").await;
    assert_eq!(doc["components"]["securitySchemes"]["bearer"]["scheme"], "bearer", "{doc}");
    for (name, op) in operations(&doc) {
        let secured = SECURED.contains(&name.as_str());
        assert_eq!(op.get("security").is_some(), secured, "{name}: security");
        assert_eq!(op["responses"].get("401").is_some(), secured, "{name}: 401");
    }
    // And the door: a token the operation needs is really needed.
    let r = client().post(gw.url("/v1/arm")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 401);
}

/// schemathesis against a gateway; returns its summary.
fn schemathesis(gw: &Gateway, token: Option<&str>) -> String {
    let bin = python().parent().unwrap().join("schemathesis");
    let mut command = Command::new(bin);
    command
        .current_dir(workspace().join("tests/api")) // its schemathesis.toml
        .args(["run", &gw.url("/openapi.json"), "--checks", "all", "--max-examples", "10"])
        .args(["--seed", "20261215", "--no-color", "-H", "X-UGV-Client: schemathesis"]);
    if let Some(t) = token {
        command.args(["-H", &format!("Authorization: Bearer {t}")]);
    }
    let out = command.output().unwrap();
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    let summary = said.rsplit("SUMMARY").next().unwrap_or(&said).to_string();
    println!("schemathesis{}: {summary}", if token.is_some() { " with a token" } else { "" });
    assert!(out.status.success(), "schemathesis found something:\n{said}");
    assert!(said.contains("Stateful"), "the stateful phase ran: {said}");
    summary
}

#[tokio::test(flavor = "multi_thread")]
async fn schemathesis_finds_nothing_without_a_token() {
    let gw = Gateway::start("openapi-fuzz", &[NO_ZENOH]);
    schemathesis(&gw, None);
    assert_eq!(client().get(gw.url("/healthz")).send().await.unwrap().status().as_u16(), 200);
}

#[tokio::test(flavor = "multi_thread")]
async fn schemathesis_finds_nothing_with_a_token() {
    let gw = Gateway::start("openapi-fuzz-token", &[NO_ZENOH, WITH_TOKEN]);
    schemathesis(&gw, Some(TOKEN));
    assert_eq!(client().get(gw.url("/healthz")).send().await.unwrap().status().as_u16(), 200);
}
