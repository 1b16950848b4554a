//! Structured fuzzing of the gateway's own decoders (proptest, seeded; failures are kept in
//! `proptest-regressions/`): trajectory JSON as HTTP and Zenoh take it — built from the
//! schema's own words with every value arbitrary — through the planner; ROS 2 CDR payloads
//! (arbitrary bytes, and sequences that declare any length); teleop setpoints through a
//! teleop session; config files with one value replaced by anything. Nothing panics, a plan
//! that is made is finite, and a refused config names a field.

#![allow(clippy::unwrap_used)] // tests fail loudly

use proptest::prelude::*;
use proptest::test_runner::{Config as Cases, RngSeed};
use serde_json::{Value, json};
use ugv_control::State;
use ugv_gateway::config::Config;
use ugv_gateway::ros2_wire::messages::{Path, Twist, TwistStamped, from_cdr};
use ugv_gateway::service::parse_trajectory;
use ugv_planner::Bounds;
use ugv_planner::teleop::{Teleop, TeleopLimits, TeleopSetpoint};

fn cases(n: u32) -> Cases {
    Cases { cases: n, rng_seed: RngSeed::Fixed(0x5eed_6a7e), ..Cases::default() }
}

/// A number as JSON: plausible, extreme, or not a number at all.
fn number() -> impl Strategy<Value = Value> {
    prop_oneof![
        40 => (0.05f64..20.0).prop_map(|v| json!(v)),
        10 => (-20.0f64..20.0).prop_map(|v| json!(v)),
        2 => prop::sample::select(vec![json!(0), json!(-1), json!(1e308), json!(-1e308), json!(5e-324), json!(u64::MAX)]),
        1 => prop::sample::select(vec![json!(null), json!("1.0"), json!(true), json!([1]), json!({})]),
    ]
}

/// Any JSON value a few levels deep.
fn any_json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![number(), ".{0,12}".prop_map(Value::String)];
    leaf.prop_recursive(3, 24, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            prop::collection::btree_map("[a-z_]{1,10}", inner, 0..4)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// `value` with each optional field of `fields` set where its draw is `Some`.
fn with(mut value: Value, fields: &[(&str, Option<Value>)]) -> Value {
    for (key, v) in fields {
        if let Some(v) = v {
            value[*key] = v.clone();
        }
    }
    value
}

/// A trajectory request shaped like the schema's (`crates/planner/src/request.rs`): its
/// kinds, fields and shapes, each value arbitrary, fields dropped or added at random.
fn trajectory() -> impl Strategy<Value = Value> {
    let opt = || prop::option::weighted(0.15, number());
    // Mostly a plausible walk (points ahead, times increasing), each value sometimes
    // replaced by anything.
    let walk = |n| {
        let step =
            (0.3f64..2.5, -1.0f64..1.0, 0.05f64..1.5, prop::option::weighted(0.05, number()));
        prop::collection::vec(step, 0..n).prop_map(|steps| {
            let (mut x, mut y, mut t) = (0.5, -0.2, 0.0);
            let walked: Vec<(Value, Value, Value)> = steps
                .into_iter()
                .map(|(dx, dy, dt, odd)| {
                    (x, y, t) = (x + dx, y + dy, t + dt);
                    let v = |v: f64| json!(v);
                    match odd {
                        Some(o) => (o.clone(), v(y), o),
                        None => (v(x), v(y), v(t)),
                    }
                })
                .collect();
            walked
        })
    };
    let waypoints_of = move |n| {
        (walk(n), prop::collection::vec((opt(), opt()), 12)).prop_map(|(walked, extras)| {
            walked
                .into_iter()
                .zip(extras)
                .map(|((x, y, _), (heading, speed))| {
                    with(
                        json!({"x_m": x, "y_m": y}),
                        &[("heading_rad", heading), ("speed_mps", speed)],
                    )
                })
                .collect::<Vec<_>>()
        })
    };
    let poses_of = move |n| {
        (walk(n), prop::collection::vec(opt(), 12)).prop_map(|(walked, extras)| {
            walked
                .into_iter()
                .zip(extras)
                .map(|((x, y, t), th)| {
                    with(json!({"t_s": t, "x_m": x, "y_m": y}), &[("theta_rad", th)])
                })
                .collect::<Vec<_>>()
        })
    };
    let limits = move || {
        prop::option::weighted(
            0.3,
            (opt(), opt(), opt(), opt(), opt()).prop_map(|(v, a, w, lat, r)| {
                with(
                    json!({}),
                    &[
                        ("max_speed_mps", v),
                        ("max_accel_mps2", a),
                        ("max_angular_rate_radps", w),
                        ("max_lateral_accel_mps2", lat),
                        ("min_turn_radius_m", r),
                    ],
                )
            }),
        )
    };
    let start = move || {
        prop::option::of(
            (number(), number(), number())
                .prop_map(|(x, y, th)| json!({"x_m": x, "y_m": y, "theta_rad": th})),
        )
    };
    let waypoints = (waypoints_of(12), limits(), any::<[bool; 3]>()).prop_map(
        |(points, limits, [stop, looped, from_here])| {
            let r = json!({"kind": "waypoints", "points": points, "stop_at_end": stop,
                           "loop": looped, "start_from_current_pose": from_here});
            with(r, &[("limits", limits)])
        },
    );
    let timed = (poses_of(8), limits()).prop_map(|(poses, limits)| {
        with(json!({"kind": "timed_poses", "poses": poses}), &[("limits", limits)])
    });
    let shape = prop::sample::select(vec!["line", "sine", "circle", "spiral"]);
    let reading = prop::option::of(prop::sample::select(vec!["S1", "S2", "S3", "S4", "S5"]));
    let primitive = (shape, number(), (opt(), opt(), opt(), opt()), reading, start()).prop_map(
        |(shape, duration, (speed, amplitude, frequency, radius), reading, start)| {
            with(
                json!({"kind": "primitive", "shape": shape, "duration_s": duration}),
                &[
                    ("speed_mps", speed),
                    ("amplitude_radps", amplitude),
                    ("frequency_radps", frequency),
                    ("radius_m", radius),
                    ("reading", reading.map(|r| json!(r))),
                    ("start", start),
                ],
            )
        },
    );
    let unicycle = (walk(10), prop::collection::vec((number(), number()), 10), start()).prop_map(
        |(walked, inputs, start)| {
            let samples: Vec<Value> = walked
                .into_iter()
                .zip(inputs)
                .map(|((_, _, t), (v, w))| json!({"t_s": t, "v_mps": v, "omega_radps": w}))
                .collect();
            with(json!({"kind": "unicycle", "samples": samples}), &[("start", start)])
        },
    );
    let shaped = prop_oneof![waypoints, timed, primitive, unicycle];
    // Sometimes a field more, one less, or the whole thing anything at all.
    prop_oneof![
        8 => shaped.clone(),
        1 => (shaped.clone(), "[a-z_]{1,8}", any_json()).prop_map(|(mut r, k, v)| {
            r[k] = v;
            r
        }),
        1 => (shaped, 0usize..6).prop_map(|(mut r, k)| {
            if let Some(o) = r.as_object_mut()
                && let Some(key) = o.keys().nth(k).cloned()
            {
                o.remove(&key);
            }
            r
        }),
        1 => any_json(),
    ]
}

/// A CDR payload: the little-endian header and arbitrary bytes, or a sequence length prefix
/// (any u32, huge ones too) ahead of a few bytes.
fn cdr() -> impl Strategy<Value = Vec<u8>> {
    let body = prop::collection::vec(any::<u8>(), 0..200);
    prop_oneof![
        body.clone().prop_map(|b| [vec![0, 1, 0, 0], b].concat()),
        (any::<u32>(), any::<u32>(), body.clone()).prop_map(|(a, b, rest)| {
            [vec![0, 1, 0, 0], a.to_le_bytes().to_vec(), b.to_le_bytes().to_vec(), rest].concat()
        }),
        body,
    ]
}

/// The shipped sim config with the value of one `key = value` line replaced by `token`.
fn mutated_config(line: usize, token: &str) -> String {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/sim.toml"))
        .unwrap();
    let assignments: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with('#') && l.contains(" = "))
        .map(|(i, _)| i)
        .collect();
    let target = assignments[line % assignments.len()];
    text.lines()
        .enumerate()
        .map(|(i, l)| match l.split_once(" = ") {
            Some((key, _)) if i == target => format!("{key} = {token}"),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

proptest! {
    #![proptest_config(cases(400))]

    #[test]
    fn trajectory_json_is_planned_finite_or_refused_naming_what(request in trajectory()) {
        let here = State { x: 0.5, y: -0.2, theta: 0.3, v: 0.2, omega: 0.0 };
        match parse_trajectory(request.clone()) {
            Ok(r) => match ugv_planner::plan::plan(&r, Some(here), &Bounds::default()) {
                Ok(plan) => {
                    let d = plan.duration();
                    prop_assert!(d >= 0.0, "{request}: duration {d}");
                    let d = if d.is_finite() { d } else { 20.0 };
                    for k in 0..=20 {
                        let s = plan.sample(d * f64::from(k) / 20.0);
                        prop_assert!(s.pose.x.is_finite() && s.pose.y.is_finite(), "{request}");
                        prop_assert!(s.inputs.v.is_finite() && s.inputs.omega.is_finite(), "{request}");
                    }
                }
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            },
            Err(e) => prop_assert!(!e.to_string().is_empty(), "{request}"),
        }
    }

    #[test]
    fn cdr_payloads_decode_or_are_refused(payload in cdr()) {
        let _ = from_cdr::<Twist>(&payload);
        let _ = from_cdr::<TwistStamped>(&payload);
        if let Ok(path) = from_cdr::<Path>(&payload) {
            prop_assert!(path.poses.len() <= payload.len(), "{} poses from {} bytes", path.poses.len(), payload.len());
        }
    }

    #[test]
    fn teleop_setpoints_are_taken_within_limits_or_refused(values in prop::collection::vec((number(), number()), 1..20)) {
        let limits = TeleopLimits::default();
        let mut session = Teleop::new(Default::default(), 0.0, limits);
        for (k, (v, w)) in values.iter().enumerate() {
            let Ok(sp) = serde_json::from_value::<TeleopSetpoint>(json!({"v_mps": v, "omega_radps": w})) else {
                continue;
            };
            let _ = session.setpoint(k as f64 * 0.05, sp);
            session.advance(0.05);
            let s = session.sample();
            prop_assert!(s.inputs.v.abs() <= limits.max_speed_mps + 1e-9, "{s:?}");
            prop_assert!(s.inputs.omega.abs() <= limits.max_angular_rate_radps + 1e-9, "{s:?}");
        }
    }
}

proptest! {
    #![proptest_config(cases(300))]

    #[test]
    fn a_config_with_any_value_anywhere_loads_or_names_the_field(
        line in any::<usize>(),
        token in prop::sample::select(vec![
            "nan", "inf", "-inf", "-1", "0", "1e308", "-1e308", "18446744073709551616", "\"\"",
            "\"x\"", "[]", "{}", "true", "[1, 2]", "{ a = 1 }", "\"127.0.0.1:99999\"", "0.0000001",
        ]),
    ) {
        let text = mutated_config(line, token);
        match toml::from_str::<Config>(&text) {
            Ok(c) => {
                if let Err(e) = c.validate() {
                    prop_assert!(e.to_string().contains(" = "), "no field named: {e}");
                }
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}

/// A `nav_msgs/Path` whose pose sequence declares 4 billion entries in a 30-byte payload is
/// refused, not allocated for.
#[test]
fn a_path_declaring_four_billion_poses_is_refused() {
    let mut payload = vec![0, 1, 0, 0]; // CDR little-endian
    payload.extend(7i32.to_le_bytes()); // stamp.sec
    payload.extend(0u32.to_le_bytes()); // stamp.nanosec
    payload.extend(5u32.to_le_bytes()); // frame_id: "odom\0"
    payload.extend(b"odom\0\0\0\0"); // and padding to 4
    payload.extend(0xFFFF_FFF0u32.to_le_bytes()); // poses: the declared length
    payload.extend([0u8; 8]);
    let decoded = from_cdr::<Path>(&payload);
    assert!(decoded.is_err(), "{:?}", decoded.map(|p| p.poses.len()));
}
