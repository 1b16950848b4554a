//! Bad input over HTTP gets the right status and a message naming what was wrong; nothing
//! changes state and the loop keeps running. Also the token, metrics and OpenAPI.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use common::*;

async fn raw(gw: &Gateway, body: &str, content_type: Option<&str>) -> (u16, serde_json::Value) {
    let mut r = client().post(gw.url("/v1/trajectories")).body(body.to_string());
    if let Some(ct) = content_type {
        r = r.header("content-type", ct);
    }
    let r = r.send().await.unwrap();
    (r.status().as_u16(), r.json().await.unwrap_or(serde_json::Value::Null))
}

#[tokio::test(flavor = "multi_thread")]
async fn bad_trajectories_are_rejected_with_status_code_and_field() {
    let gw = Gateway::start("bad", &[("body_limit_bytes = 1048576", "body_limit_bytes = 4096")]);
    let before = state(&gw).await;
    let json = Some("application/json");
    // (body, content type, status, error code, field)
    type Case<'a> = (&'a str, Option<&'a str>, u16, &'a str, Option<&'a str>);
    let cases: &[Case] = &[
        (
            r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0},"#,
            json,
            400,
            "malformed_json",
            None,
        ),
        (
            r#"{"kind": "waypoints", "points": [{"x_m": "zero", "y_m": 0}]}"#,
            json,
            422,
            "invalid_request",
            Some("points[0].x_m"),
        ),
        (
            r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0, "z_m": 1}]}"#,
            json,
            422,
            "invalid_request",
            Some("points[0].z_m"),
        ),
        (
            r#"{"kind": "waypoints", "points": [{"x_m": "NaN", "y_m": 0}, {"x_m": 1, "y_m": 0}]}"#,
            json,
            422,
            "invalid_request",
            Some("points[0].x_m"),
        ),
        (
            r#"{"kind": "waypoints", "points": [{"x_m": 1e999, "y_m": 0}, {"x_m": 1, "y_m": 0}]}"#,
            json,
            400,
            "malformed_json",
            None,
        ),
        (r#"{"kind": "waypoints", "points": []}"#, json, 422, "unplannable", Some("points")),
        (
            r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 0, "y_m": 0}]}"#,
            json,
            422,
            "unplannable",
            Some("points[1]"),
        ),
        (r#"{"kind": "teleport"}"#, json, 422, "invalid_request", None),
        (
            r#"{"kind": "primitive", "shape": "line", "duration_s": 5}"#,
            Some("text/plain"),
            415,
            "unsupported_media_type",
            None,
        ),
        (
            r#"{"kind": "primitive", "shape": "line", "duration_s": 5}"#,
            None,
            415,
            "unsupported_media_type",
            None,
        ),
        (
            r#"{"kind": "primitive", "shape": "line", "duration_s": 5, "start": {"x_m": 30, "y_m": 0, "theta_rad": 0}}"#,
            json,
            409,
            "start_too_far",
            None,
        ),
    ];
    for (body, ct, status, code, field) in cases {
        let (got, reply) = raw(&gw, body, *ct).await;
        assert_eq!(got, *status, "{body}: {reply}");
        assert_eq!(reply["error"], *code, "{body}: {reply}");
        assert!(!reply["detail"].as_str().unwrap().is_empty(), "{reply}");
        if let Some(field) = field {
            assert_eq!(reply["field"], *field, "{body}: {reply}");
        }
    }
    let big = format!(
        r#"{{"kind": "waypoints", "points": [{}]}}"#,
        vec![r#"{"x_m": 1, "y_m": 1}"#; 400].join(",")
    );
    let (got, reply) = raw(&gw, &big, json).await;
    assert_eq!((got, reply["error"].as_str()), (413, Some("body_too_large")), "{reply}");
    let r = client()
        .post(gw.url("/v1/trajectories?mode=sideways"))
        .header("content-type", "application/json")
        .body("{}")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);

    let after = state(&gw).await;
    assert_eq!(after["mode"], "disarmed");
    assert_eq!(after["trajectory_id"], 0, "nothing was accepted");
    assert!(after["seq"].as_u64() > before["seq"].as_u64(), "the loop keeps running");
    let r = client().get(gw.url("/v1/trajectories/current")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 404);
    let r = client().delete(gw.url("/v1/trajectories/current")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 404);
    assert_eq!(post(&gw, "/v1/reset").await.0, 409, "nothing to reset");
    assert_eq!(post(&gw, "/v1/disarm").await.0, 409, "already disarmed");
}

#[tokio::test(flavor = "multi_thread")]
async fn a_configured_token_guards_every_mutating_endpoint() {
    let token = "correct-horse-battery-staple";
    let gw = Gateway::start(
        "token",
        &[
            ("# token = \"at-least-16-characters\"", &format!("token = \"{token}\"")),
            ("[zenoh]\nenabled = true", "[zenoh]\nenabled = false"),
        ],
    );
    let line = r#"{"kind": "primitive", "shape": "line", "duration_s": 5}"#;
    for (path, body) in [
        ("/v1/trajectories", Some(line)),
        ("/v1/arm", None),
        ("/v1/estop", None),
        ("/v1/reset", None),
    ] {
        for auth in [None, Some("Bearer wrong-token-wrong-token")] {
            let mut r = client()
                .post(gw.url(path))
                .header("content-type", "application/json")
                .body(body.unwrap_or("").to_string());
            if let Some(a) = auth {
                r = r.header("authorization", a);
            }
            let r = r.send().await.unwrap();
            assert_eq!(r.status().as_u16(), 401, "{path} with {auth:?}");
            let reply: serde_json::Value = r.json().await.unwrap();
            assert_eq!(reply["error"], "unauthorized");
        }
    }
    let r = client().delete(gw.url("/v1/trajectories/current")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 401);
    assert_eq!(state(&gw).await["mode"], "disarmed", "nothing happened");
    let r = client()
        .post(gw.url("/v1/arm"))
        .header("authorization", format!("Bearer {token}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    // Reading needs no token.
    assert_eq!(client().get(gw.url("/v1/state")).send().await.unwrap().status().as_u16(), 200);
}

#[tokio::test(flavor = "multi_thread")]
async fn metrics_health_and_openapi() {
    let gw404 =
        Gateway::start("json-404", &[("[zenoh]\nenabled = true", "[zenoh]\nenabled = false")]);
    let r = client().get(gw404.url("/v1/nowhere")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 404);
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"], "not_found", "{body}");
    let r = client().put(gw404.url("/v1/arm")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 405);
    assert_eq!(r.headers()["allow"], "POST");
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"], "method_not_allowed", "{body}");
    // Methods no route serves reach routing without a body or a content type: 405 too.
    for method in ["TRACE", "PROPFIND"] {
        let method = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        let r = reqwest::Client::new()
            .request(method.clone(), gw404.url("/v1/trajectories/current"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 405, "{method}");
        assert_eq!(r.headers()["allow"], "GET,HEAD,DELETE", "{method}");
    }
    drop(gw404);
    let gw = Gateway::start("metrics", &[]);
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let text = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    for name in [
        "ugv_tick_jitter_seconds_bucket{le=\"+Inf\"}",
        "ugv_tick_overruns_total",
        "ugv_faults_total{reason=\"stale_state\"} 0",
        "ugv_mode 0",
        "ugv_tracking_error_xe_meters",
    ] {
        assert!(text.contains(name), "{name} missing from\n{text}");
    }
    let ticks = ugv_gateway::service::telemetry::metric(&text, "ugv_ticks_total");
    assert!(ticks > 50.0, "{ticks} ticks in 0.3 s at 500 Hz");
    // The histogram reads back: cumulative, ending at +Inf with every tick but the first.
    let buckets = ugv_gateway::service::telemetry::jitter_buckets(&text);
    assert!(buckets.len() > 3 && buckets.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1));
    let last = buckets.last().unwrap();
    assert!(last.0.is_infinite() && last.1 as f64 >= ticks - 2.0, "{buckets:?} vs {ticks} ticks");
    let p50 = ugv_gateway::service::telemetry::bucket_quantile(&buckets, 0.5);
    assert!(p50 <= ugv_gateway::service::telemetry::bucket_quantile(&buckets, 0.99));
    let health: serde_json::Value =
        client().get(gw.url("/healthz")).send().await.unwrap().json().await.unwrap();
    assert_eq!(health["mode"], "disarmed");
    let doc: serde_json::Value =
        client().get(gw.url("/openapi.json")).send().await.unwrap().json().await.unwrap();
    for path in [
        "/v1/trajectories",
        "/v1/trajectories/current",
        "/v1/arm",
        "/v1/state",
        "/v1/telemetry",
        "/v1/teleop",
        "/metrics",
    ] {
        assert!(doc["paths"][path].is_object(), "{path} missing from the OpenAPI document");
    }
    assert!(doc["components"]["schemas"]["TrajectoryRequest"].is_object());
    assert!(doc["components"]["schemas"]["WaypointPath"].is_object());
}
