//! A simulated run as MCAP, on the gateway recording's `/telemetry` channel with the same
//! field names (`x_m`, `xe_m`, `estimate_nm`, …; the plant of eq. (1), the reference of
//! eqs. (3)–(4), the errors of eq. (5), the estimates and torques), so one Foxglove layout
//! plots both. Log times are the simulated time from 0.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use serde_json::json;
use ugv_control::simulate::Step;

/// The JSON Schema of one `/telemetry` message of a simulated run.
fn schema() -> String {
    let number = json!({"type": "number"});
    let pair = json!({"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2});
    let mut properties = serde_json::Map::new();
    for name in [
        "t_s",
        "x_m",
        "y_m",
        "theta_rad",
        "v_mps",
        "omega_radps",
        "xr_m",
        "yr_m",
        "thetar_rad",
        "xe_m",
        "ye_m",
        "thetae_rad",
        "ve_mps",
        "omegae_radps",
    ] {
        properties.insert(name.into(), number.clone());
    }
    properties.insert("torque_nm".into(), pair.clone());
    properties.insert("estimate_nm".into(), pair);
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "ugv-sim telemetry (a subset of the gateway's StateReport)",
        "type": "object",
        "properties": properties,
        "required": properties.keys().collect::<Vec<_>>(),
    })
    .to_string()
}

/// One sample as the gateway's field names say it.
fn message(s: &Step) -> serde_json::Value {
    let (p, r, o) = (&s.state.plant, &s.state.reference, &s.output);
    let k = &o.kinematic;
    json!({
        "t_s": s.t, "x_m": p.x, "y_m": p.y, "theta_rad": p.theta, "v_mps": p.v,
        "omega_radps": p.omega, "xr_m": r.x, "yr_m": r.y, "thetar_rad": r.theta,
        "xe_m": k.xe, "ye_m": k.ye, "thetae_rad": k.theta_e, "ve_mps": o.ve,
        "omegae_radps": o.omega_e, "torque_nm": o.tau, "estimate_nm": o.estimate,
    })
}

/// Writes `samples` to `out` as MCAP, with `scenario` (its TOML or description) as metadata.
pub fn write<W: Write + Seek>(out: W, samples: &[Step], scenario: &str) -> anyhow::Result<()> {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(concat!("ugv-sim ", env!("CARGO_PKG_VERSION")))
        .create(out)?;
    let schema = w.add_schema("ugv.SimTelemetry", "jsonschema", schema().as_bytes())?;
    let channel = w.add_channel(schema, "/telemetry", "json", &BTreeMap::new())?;
    for (i, s) in samples.iter().enumerate() {
        let ns = (s.t * 1e9).round().max(0.0) as u64;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i as u32,
            log_time: ns,
            publish_time: ns,
        };
        w.write_to_known_channel(&header, message(s).to_string().as_bytes())?;
    }
    let metadata = BTreeMap::from([("scenario".to_string(), scenario.to_string())]);
    w.write_metadata(&mcap::records::Metadata { name: "ugv-sim".into(), metadata })?;
    w.finish()?;
    Ok(())
}
