//! The `ugv-sim` binary as a user runs it: the golden run, Table 4's reproduction and the
//! finding about the printed gains, the figures, and clear errors for bad arguments.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ugv_sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ugv-sim")).args(args).output().expect("ugv-sim starts")
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ugv-sim-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn parse_csv(text: &str) -> (String, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header = lines.next().expect("a header").to_string();
    let rows =
        lines.map(|l| l.split(',').map(|c| c.parse().expect("numeric cell")).collect()).collect();
    (header, rows)
}

#[test]
fn golden_run_matches_the_fixture() {
    let csv = scratch("golden").join("run.csv");
    let out = ugv_sim(&[
        "run",
        "--preset",
        "fitted",
        "--reference",
        "spiral",
        "--spiral",
        "S3",
        "--controller",
        "improved-ii",
        "--dt",
        "1e-4",
        "--horizon",
        "50",
        "--sample-every",
        "0.1",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let fixture = workspace().join("tests/fixtures/golden/improved-ii-spiral-s3.csv");
    let (want_header, want) = parse_csv(&std::fs::read_to_string(fixture).unwrap());
    let (got_header, got) = parse_csv(&std::fs::read_to_string(&csv).unwrap());
    assert_eq!(got_header, want_header);
    assert_eq!(
        got_header,
        "t,x,y,theta,v,omega,xr,yr,thetar,xe,ye,thetae,ve,omegae,tau1,tau2,est1,est2"
    );
    assert_eq!(got.len(), 501);
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        for (c, (a, b)) in g.iter().zip(w).enumerate() {
            assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "row {i} column {c}: {a} vs {b}");
        }
    }
    // stdout carries the run's metrics.
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("rms_xe") && text.contains("final_error_tau_d2"), "{text}");
}

fn table4() -> serde_json::Value {
    let out = ugv_sim(&["table4", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("JSON")
}

#[test]
fn table4_fitted_gains_reproduce_the_paper_and_printed_gains_do_not() {
    let t = table4();
    for law in ["lyapunov", "sontag", "ii", "improved-ii"] {
        for preset in ["fitted", "paper-table2"] {
            let cells = t[preset][law].as_object().expect("metrics of a law");
            assert_eq!(cells.len(), 10, "{preset}/{law}: 5 RMS, 3 max, 2 final errors");
        }
    }
    // The headline controller with the fitted gains: every tracking cell within a factor 1.6.
    for (metric, cell) in t["fitted"]["improved-ii"].as_object().unwrap() {
        let ratio = cell["ratio"].as_f64().unwrap();
        if metric.starts_with("rms") || metric.starts_with("max") {
            assert!((0.6..1.6).contains(&ratio), "fitted improved-ii {metric}: ratio {ratio}");
        }
    }
    // The printed Table 2 gains give position errors far above Table 4 (the finding).
    let printed = t["paper-table2"]["improved-ii"]["rms_xe"]["ratio"].as_f64().unwrap();
    assert!(printed > 50.0, "paper-table2 rms_xe ratio {printed}");
    // Parameter convergence: I&I yes, the baselines no.
    let final_err = |p: &str, law: &str, k: &str| t[p][law][k]["ours"].as_f64().unwrap();
    assert!(final_err("fitted", "improved-ii", "final_error_tau_d2") < 1e-12);
    assert!(final_err("fitted", "improved-ii", "final_error_tau_d1") < 1e-4);
    assert!(final_err("fitted", "lyapunov", "final_error_tau_d1") > 1.0);
    assert!(final_err("fitted", "sontag", "final_error_tau_d1") > 1.0);
}

#[test]
fn table4_text_shows_ours_paper_and_ratio() {
    let out = ugv_sim(&["table4"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for word in ["preset paper-table2", "preset fitted", "ours", "paper", "ratio", "improved-ii"] {
        assert!(text.contains(word), "missing {word:?} in\n{text}");
    }
}

#[test]
fn figures_are_written_as_svg_and_png() {
    let dir = scratch("figures");
    let square = workspace().join("configs/paths/square.json");
    let out =
        ugv_sim(&["figures", "--out", dir.to_str().unwrap(), "--path", square.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let svg = std::fs::read_to_string(dir.join("path_tracking.svg")).expect("path figure");
    assert!(svg.contains("planned") && svg.contains("driven"));
    for n in 4..=12 {
        let stem = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .find(|f| f.starts_with(&format!("fig{n:02}_")) && f.ends_with(".svg"))
            .unwrap_or_else(|| panic!("figure {n} missing"));
        let svg = std::fs::read_to_string(dir.join(&stem)).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<polyline"), "{stem} has no curves");
        let png = std::fs::read(dir.join(stem.replace(".svg", ".png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}: PNG signature");
    }
}

fn fails_naming(args: &[&str], needles: &[&str]) {
    let out = ugv_sim(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "{args:?}: stderr does not name {n:?}:\n{err}");
    }
}

#[test]
fn bad_arguments_fail_with_a_clear_message() {
    fails_naming(&["run", "--controller", "pid"], &["pid", "improved-ii"]);
    fails_naming(&["run", "--dt", "0"], &["dt_s", "0", "> 0"]);
    fails_naming(&["run", "--dt", "-1e-3"], &["dt_s", "-0.001"]);
    fails_naming(&["run", "--dt", "NaN"], &["dt_s", "NaN"]);
    fails_naming(&["run", "--horizon", "1e12"], &["horizon_s", "1000000000000"]);
    fails_naming(&["run", "--horizon", "1e6", "--dt", "0.01"], &["too large for memory"]);
    fails_naming(&["run", "--param", "k1=-1"], &["k1", "-1", "> 0"]);
    fails_naming(&["run", "--param", "kappa=1"], &["kappa", "k1"]);
    fails_naming(&["run", "--param", "k1"], &["NAME=VALUE"]);
    fails_naming(&["run", "--param", "tau_d1=inf"], &["tau_d1_nm", "inf"]);
    fails_naming(&["run", "--spiral", "S9"], &["S9", "S1"]);
    fails_naming(&["run", "--friction-step", "10:60"], &["10:60", "T:TAU1,TAU2"]);
    fails_naming(&["run", "--preset", "fast"], &["fast", "paper-table2"]);
    // A real rover's J with the paper's gains: the continuous loop is stiff in eq. (20)'s
    // σ2ρ2/J² = 306 s⁻¹, and RK4 at 10 ms ended in NaN. Refused, naming the rate.
    let rover = ["run", "--reference", "spiral", "--param", "J=0.7", "--param", "m=16"];
    let coarse = [&rover[..], &["--dt", "0.01"]].concat();
    fails_naming(&coarse, &["run.dt_s = 0.01", "sigma2·rho2/J² = 306.1224", "8.167e-3"]);
    let fine = [&rover[..], &["--dt", "1e-3", "--horizon", "10"]].concat();
    let out = ugv_sim(&fine);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && !text.contains("NaN"), "{text}");
    let bad = scratch("bad-config").join("bad.toml");
    let text = std::fs::read_to_string(workspace().join("configs/paper/fitted.toml")).unwrap();
    std::fs::write(&bad, text.replace("[gains]", "[gains]\nk6 = 1.0")).unwrap();
    fails_naming(&["run", "--config", bad.to_str().unwrap()], &["k6", "bad.toml"]);
}

#[test]
fn friction_step_run_reports_its_settling_time() {
    let out = ugv_sim(&["run", "--friction-step", "10:60,60", "--horizon", "30", "--dt", "5e-4"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let settle: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("settling_time_s "))
        .expect("a settling time")
        .parse()
        .unwrap();
    assert!(settle > 0.0 && settle < 20.0, "settling time {settle}");
}

#[test]
fn every_shipped_config_and_path_loads() {
    let mut seen = 0;
    for dir in ["configs/paper", "configs/paths"] {
        for entry in std::fs::read_dir(workspace().join(dir)).unwrap() {
            let path = entry.unwrap().path();
            let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
            let args: Vec<String> = match ext {
                "toml" => vec![
                    "run".into(),
                    "--config".into(),
                    path.display().to_string(),
                    "--horizon".into(),
                    "1".into(),
                ],
                "json" => vec![
                    "run".into(),
                    "--path".into(),
                    path.display().to_string(),
                    "--dt".into(),
                    "1e-3".into(),
                ],
                _ => continue,
            };
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let out = ugv_sim(&args);
            assert!(
                out.status.success(),
                "{}: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            if ext == "json" {
                let text = String::from_utf8_lossy(&out.stdout);
                let miss: f64 = text
                    .lines()
                    .find_map(|l| l.strip_prefix("final_position_error_m "))
                    .expect("a final error")
                    .parse()
                    .unwrap();
                assert!(miss < 0.01, "{}: ends {miss} m from the planned end", path.display());
            }
            seen += 1;
        }
    }
    assert_eq!(seen, 5, "two scenario files and three paths");
}

#[test]
fn a_bad_path_file_is_named_with_its_field() {
    let file = scratch("bad-path").join("bad.json");
    std::fs::write(
        &file,
        r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 0, "y_m": 0}]}"#,
    )
    .unwrap();
    fails_naming(&["run", "--path", file.to_str().unwrap()], &["bad.json", "points[1]", "repeats"]);
}

/// `ugv-sim run --mcap`: the run as MCAP, read by the `mcap` package from PyPI
/// (`tests/recording/read_mcap.py`, also validating each message against its JSON Schema),
/// with the same samples as the CSV of the same run. Needs the venv `tests/run.sh` makes
/// (or `UGV_PYTHON`).
#[test]
fn a_run_written_as_mcap_reads_back_in_python_with_the_csvs_values() {
    let dir = scratch("mcap");
    let (csv, mcap) = (dir.join("run.csv"), dir.join("run.mcap"));
    let out = ugv_sim(&[
        "run",
        "--preset",
        "fitted",
        "--horizon",
        "10",
        "--sample-every",
        "0.01",
        "--csv",
        csv.to_str().unwrap(),
        "--mcap",
        mcap.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let python = std::env::var_os("UGV_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("target/pyenv/bin/python"));
    let read = Command::new(python)
        .arg(workspace().join("tests/recording/read_mcap.py"))
        .arg(&mcap)
        .output()
        .expect("the Python reader starts");
    assert!(read.status.success(), "{}", String::from_utf8_lossy(&read.stderr));
    let r: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();
    assert_eq!(
        r["channels"],
        serde_json::json!([["/telemetry", "json", "ugv.SimTelemetry", "jsonschema"]])
    );
    assert_eq!(r["invalid"], serde_json::json!([]));
    let (_, rows) = parse_csv(&std::fs::read_to_string(&csv).unwrap());
    assert_eq!(r["counts"]["/telemetry"].as_u64(), Some(rows.len() as u64));
    let last = rows.last().unwrap();
    for (key, column) in [("t_s", 0), ("x_m", 1), ("y_m", 2), ("xe_m", 9), ("estimate_nm", 16)] {
        let got = &r["last"][key];
        let got = got.as_f64().or_else(|| got[0].as_f64()).unwrap();
        assert!(
            (got - last[column]).abs() <= 1e-12 * (1.0 + got.abs()),
            "{key}: {got} vs {}",
            last[column]
        );
    }
    assert!(r["metadata"]["ugv-sim"]["scenario"].as_str().unwrap().contains("horizon_s: 10.0"));
}
