//! `POST /v1/identify` on the embedded simulator, whose true rover (18 kg, J = 0.9 kg·m²,
//! uneven wheel friction, and the shipped config's lumped τd on top) is not the config's
//! model (15 kg, 0.6 kg·m²): from rest and armed the manoeuvre finds it, and the `[vehicle]`
//! section it answers passes `--check-config` in the config; before arming, in too little
//! room, or e-stopped halfway it refuses or aborts, saying why, and the rover stops. The
//! subcommand does the same from the command line.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::time::Duration;

use common::*;
use serde_json::Value;

const TRUE_ROVER: &str = "vehicle = { mass_kg = 18.0, inertia_kg_m2 = 0.9, wheel_radius_m = 0.127, half_wheelbase_m = 0.25 }";
const TRUE_FRICTION: &str =
    "wheel_friction = { coulomb_nm = [0.3, 0.45], viscous_nm_s_per_rad = [0.02, 0.03] }";

/// The shipped sim config, its simulated rover the true one above (the README's example).
fn config() -> String {
    config_text(&[
        (
            "# wheel_friction = { coulomb_nm = [0.3, 0.4], viscous_nm_s_per_rad = [0.02, 0.03] }",
            TRUE_FRICTION,
        ),
        (
            "# vehicle = { mass_kg = 18.0, inertia_kg_m2 = 0.9, wheel_radius_m = 0.127, half_wheelbase_m = 0.25 }",
            TRUE_ROVER,
        ),
    ])
}

/// POST /v1/identify, waiting as long as a manoeuvre takes.
async fn identify(gw: &Gateway, body: &str) -> (u16, Value) {
    post_json_within(gw, "/v1/identify", body, Duration::from_secs(90)).await
}

#[tokio::test(flavor = "multi_thread")]
async fn the_manoeuvre_finds_the_simulated_rover_and_its_section_passes_the_config_check() {
    let text = config();
    let gw = Gateway::start_with_text("identify", &text);
    // Not armed: refused, nothing moves.
    let (status, body) = identify(&gw, r#"{"room_m": 1.5}"#).await;
    assert_eq!((status, body["error"].as_str()), (409, Some("not_ready")), "{body}");
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    let (status, body) = identify(&gw, r#"{"room_m": 0.02}"#).await;
    assert_eq!((status, body["field"].as_str()), (422, Some("room_m")), "{body}");
    let (status, body) = identify(&gw, r#"{"room_m": 1.5, "speed": 1}"#).await;
    assert_eq!(status, 422, "an unknown field: {body}");

    let (status, r) = identify(&gw, r#"{"room_m": 1.5}"#).await;
    assert_eq!(status, 200, "{r}");
    println!("identified: {r:#}");
    let value = |v: &Value| v["value"].as_f64().unwrap();
    let (m, j) = (value(&r["mass_kg"]), value(&r["inertia_kg_m2"]));
    assert!((m / 18.0 - 1.0).abs() < 0.1, "m = {m} kg, truly 18");
    assert!((j / 0.9 - 1.0).abs() < 0.1, "J = {j} kg·m², truly 0.9");
    for (wheel, truth) in [(0, 0.3), (1, 0.45)] {
        let c = value(&r["coulomb_nm"][wheel]);
        assert!((c / truth - 1.0).abs() < 0.2, "wheel {wheel}: Coulomb {c} N·m, truly {truth}");
    }
    let s = state(&gw).await;
    assert_eq!(s["mode"], "finished", "the manoeuvre ended as a trajectory: {s}");
    assert!(f(&s, "x_m").hypot(f(&s, "y_m")) < 1.5 + 0.25, "within its room: {s}");

    // The answered section, in place of the config's, passes the config check.
    let section = r["vehicle_toml"].as_str().unwrap();
    let start = text.find("\n[vehicle]").unwrap() + 1;
    let end = start + text[start..].find("\n[limits]").unwrap();
    let identified = format!("{}{}{}", &text[..start], section, &text[end..]);
    let file = temp_dir("identify-check").join("identified.toml");
    std::fs::write(&file, &identified).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
        .arg("--check-config")
        .arg(&file)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}\n{identified}", String::from_utf8_lossy(&out.stderr));
}

#[tokio::test(flavor = "multi_thread")]
async fn an_e_stop_aborts_the_manoeuvre_and_the_rover_stays_stopped() {
    let gw = Gateway::start_with_text("identify-estop", &config());
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    let running = identify(&gw, r#"{"room_m": 1.5}"#);
    let stop = async {
        wait_for(&gw, Duration::from_secs(10), "the manoeuvre", |s| s["mode"] == "tracking").await;
        tokio::time::sleep(Duration::from_secs(3)).await;
        post(&gw, "/v1/estop").await
    };
    let ((status, body), (estop, _)) = tokio::join!(running, stop);
    assert_eq!(estop, 200);
    assert_eq!((status, body["error"].as_str()), (409, Some("aborted")), "{body}");
    assert!(body["detail"].as_str().unwrap().contains("EStopped"), "{body}");
    let s = wait_for(&gw, Duration::from_secs(5), "rest", |s| f(s, "v_mps").abs() < 1e-3).await;
    assert_eq!(s["mode"], "e_stopped", "{s}");
}

/// `ugv-gateway identify`: the gateway runs as configured, arms (`--arm`), identifies, prints
/// and writes the section, and exits 0; refused, it exits 1 saying why.
#[tokio::test(flavor = "multi_thread")]
async fn the_subcommand_identifies_writes_the_section_and_exits() {
    let dir = temp_dir("identify-cli");
    let (file, out) = (dir.join("gateway.toml"), dir.join("vehicle.toml"));
    std::fs::write(&file, config()).unwrap();
    let run = |room: &'static str| {
        let (file, out) = (file.clone(), out.clone());
        tokio::task::spawn_blocking(move || {
            std::process::Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
                .args(["identify", "--arm", "--room-m", room, "--out"])
                .arg(&out)
                .arg("--config")
                .arg(&file)
                .env("RUST_LOG", "warn")
                .output()
                .unwrap()
        })
    };
    let refused = run("0.02").await.unwrap();
    let said = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{said}");
    assert!(said.contains("room_m = 0.02"), "{said}");
    assert!(!out.exists(), "nothing written on a refusal");

    let done = run("1.5").await.unwrap();
    assert!(done.status.success(), "{}", String::from_utf8_lossy(&done.stderr));
    let section = std::fs::read_to_string(&out).unwrap();
    let table: toml::Table = toml::from_str(&section).unwrap();
    let m = table["vehicle"]["mass_kg"].as_float().unwrap();
    assert!((m / 18.0 - 1.0).abs() < 0.1, "{section}");
    assert!(String::from_utf8_lossy(&done.stdout).contains(&section), "printed as written");
}

/// The RMS position error of the slalom on a gateway running `text`, m (from arm to end).
async fn slalom_rms(name: &str, text: &str) -> f64 {
    let gw = Gateway::start_with_text(name, text);
    let path = std::fs::read_to_string(workspace().join("configs/paths/slalom.json")).unwrap();
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    let (status, body) = post_json(&gw, "/v1/trajectories", &path).await;
    assert_eq!(status, 201, "{body}");
    let (mut sum, mut n) = (0.0, 0);
    let end = wait_for(&gw, Duration::from_secs(40), "the slalom's end", |s| {
        if s["mode"] == "tracking" {
            sum += f(s, "xe_m").powi(2) + f(s, "ye_m").powi(2);
            n += 1;
        }
        s["mode"] == "finished" || s["mode"] == "fault"
    })
    .await;
    assert_eq!(end["mode"], "finished", "{end}");
    (sum / n as f64).sqrt()
}

/// Using what was identified: the slalom on the simulated rover with the identified
/// `[vehicle]` (and the gains `[control.tuning]` derives from it) tracks within 20 % of the
/// run given the true model, and no worse than with the config's wrong one.
#[tokio::test(flavor = "multi_thread")]
async fn the_identified_model_tracks_as_well_as_the_true_one() {
    let text = config();
    let gw = Gateway::start_with_text("identify-use", &text);
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    let (status, r) = identify(&gw, r#"{"room_m": 1.5}"#).await;
    assert_eq!(status, 200, "{r}");
    drop(gw);
    let start = text.find("\n[vehicle]").unwrap() + 1;
    let end = start + text[start..].find("\n[limits]").unwrap();
    let with = |section: &str| format!("{}{}{}", &text[..start], section, &text[end..]);
    let identified = slalom_rms("identified", &with(r["vehicle_toml"].as_str().unwrap())).await;
    let true_section = "[vehicle]\nmass_kg = 18.0\ninertia_kg_m2 = 0.9\nwheel_radius_m = 0.127\nhalf_wheelbase_m = 0.25\n";
    let truth = slalom_rms("true-model", &with(true_section)).await;
    let wrong = slalom_rms("wrong-model", &text).await;
    println!(
        "slalom RMS: identified model {:.2} mm, true model {:.2} mm, the config's {:.2} mm",
        identified * 1e3,
        truth * 1e3,
        wrong * 1e3
    );
    assert!(identified <= 1.2 * truth, "identified {identified} m against true {truth} m");
    assert!(identified <= 1.2 * wrong, "identified {identified} m against the config's {wrong} m");
}
