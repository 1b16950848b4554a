//! `ugv-plant`'s command line: bad arguments are refused with a message naming them, and a
//! missing interface is an error, not a crash. (Its behaviour on a bus is tested on vcan by
//! `tests/vcan/run.sh`.)

#![allow(clippy::unwrap_used)] // tests fail loudly

use std::process::Command;

fn plant(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-plant")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn bad_arguments_are_named() {
    let (ok, err) = plant(&["--tau-d", "5"]);
    assert!(!ok && err.contains("expected A,B"), "{err}");
    let (ok, err) = plant(&["--nodes", "1,x"]);
    assert!(!ok && err.contains("\"x\" is not a number"), "{err}");
    let (ok, err) = plant(&["--step", "10-60"]);
    assert!(!ok && err.contains("T:A,B"), "{err}");
}

#[test]
fn a_missing_interface_is_a_clear_error() {
    let (ok, err) = plant(&["--iface", "nosuchcan0"]);
    assert!(!ok && err.contains("nosuchcan0"), "{err}");
}
