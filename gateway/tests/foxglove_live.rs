//! Foxglove live: a plain WebSocket client (tokio-tungstenite, no Foxglove code) does what
//! the Foxglove app does on "Open connection": reads `serverInfo` and `advertise`,
//! subscribes to channels and decodes the binary message frames of the protocol
//! (`0x01 | u32 subscription | u64 log time | payload`).

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::time::{Duration, Instant};

use common::*;
use futures::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

fn foxglove_gateway(name: &str) -> (Gateway, u16) {
    let port = free_port();
    let on = format!("enabled = true\nbind = \"127.0.0.1:{port}\"");
    let gw = Gateway::start(name, &[("enabled = false\nbind = \"127.0.0.1:8765\"", &on)]);
    (gw, port)
}

async fn connect(
    port: u16,
    subprotocols: &str,
) -> Result<
    (
        tokio_tungstenite::WebSocketStream<
            tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
        >,
        String,
    ),
    String,
> {
    let mut request = format!("ws://127.0.0.1:{port}").into_client_request().unwrap();
    request.headers_mut().insert("sec-websocket-protocol", subprotocols.parse().unwrap());
    match tokio_tungstenite::connect_async(request).await {
        Ok((ws, response)) => {
            let chosen = response.headers()["sec-websocket-protocol"].to_str().unwrap().to_string();
            Ok((ws, chosen))
        }
        Err(e) => Err(e.to_string()),
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_websocket_client_subscribes_and_decodes_the_telemetry() {
    let (gw, port) = foxglove_gateway("foxglove");
    // Only the old protocol name: the SDK refuses it (the message set is the same).
    let refused =
        tokio::time::timeout(Duration::from_secs(5), connect(port, "foxglove.websocket.v1"))
            .await
            .expect("an answer to the handshake")
            .unwrap_err();
    println!("only foxglove.websocket.v1: {refused}");
    assert!(refused.contains("400"), "{refused}");
    // As current Foxglove (and Lichtblick since it added the new name) offers it.
    let both = connect(port, "foxglove.websocket.v1, foxglove.sdk.v1");
    let (mut ws, chosen) =
        tokio::time::timeout(Duration::from_secs(5), both).await.unwrap().unwrap();
    assert_eq!(chosen, "foxglove.sdk.v1");

    let mut channels = Vec::new();
    let mut info = Value::Null;
    let until = Instant::now() + Duration::from_secs(5);
    while (info.is_null() || channels.len() < 3) && Instant::now() < until {
        let next = tokio::time::timeout(Duration::from_millis(500), ws.next()).await;
        let Ok(Some(Ok(Message::Text(text)))) = next else { continue };
        let m: Value = serde_json::from_str(&text).unwrap();
        match m["op"].as_str() {
            Some("serverInfo") => info = m,
            Some("advertise") => channels.extend(m["channels"].as_array().unwrap().iter().cloned()),
            _ => {}
        }
    }
    println!("serverInfo {info}");
    assert_eq!(info["name"], "ugv-gateway");
    let capabilities = info["capabilities"].as_array().cloned().unwrap_or_default();
    assert!(!capabilities.contains(&json!("clientPublish")), "read-only: {capabilities:?}");
    let channel = |topic: &str| channels.iter().find(|c| c["topic"] == topic).cloned().unwrap();
    let telemetry = channel("/telemetry");
    assert_eq!(
        (&telemetry["encoding"], &telemetry["schemaName"], &telemetry["schemaEncoding"]),
        (&json!("json"), &json!("ugv.StateReport"), &json!("jsonschema"))
    );
    let schema: Value = serde_json::from_str(telemetry["schema"].as_str().unwrap()).unwrap();
    assert_eq!(schema["$ref"], "#/$defs/StateReport");
    let transitions = channel("/transitions");
    let subscribe = json!({"op": "subscribe", "subscriptions": [
        {"id": 7, "channelId": telemetry["id"]}, {"id": 8, "channelId": transitions["id"]}]});
    ws.send(Message::Text(subscribe.to_string().into())).await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(post(&gw, "/v1/arm").await.0, 200);

    let (mut seqs, mut changes) = (Vec::new(), Vec::new());
    let until = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < until {
        let next = tokio::time::timeout(Duration::from_millis(200), ws.next()).await;
        let Ok(Some(Ok(Message::Binary(frame)))) = next else { continue };
        assert_eq!(frame[0], 0x01, "message data");
        let subscription = u32::from_le_bytes(frame[1..5].try_into().unwrap());
        let payload: Value = serde_json::from_slice(&frame[13..]).unwrap();
        match subscription {
            7 => seqs.push(payload["seq"].as_u64().unwrap()),
            8 => changes.push(payload["to"].clone()),
            other => panic!("subscription {other}"),
        }
    }
    println!("foxglove live: {} telemetry messages in 1.5 s, transitions {changes:?}", seqs.len());
    assert!((50..=100).contains(&seqs.len()), "{} at 50 Hz in 1.5 s", seqs.len());
    assert!(seqs.windows(2).all(|w| w[1] - w[0] == 10), "every 10th tick of 500 Hz: {seqs:?}");
    assert!(changes.contains(&json!("armed")), "{changes:?}");
    drop(gw);
}
