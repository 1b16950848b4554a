//! The run CSV: one row per sample, angles continuous as integrated, `est` = the law's
//! estimate of (τd1, τd2). Values are printed in Rust's shortest round-trip scientific form.

use std::io::Write;

use ugv_control::simulate::Step;

/// The CSV header, fixed by the simulator's interface.
pub const HEADER: &str =
    "t,x,y,theta,v,omega,xr,yr,thetar,xe,ye,thetae,ve,omegae,tau1,tau2,est1,est2";

/// The values of one row, in header order.
pub fn row(s: &Step) -> [f64; 18] {
    let (p, r, o) = (&s.state.plant, &s.state.reference, &s.output);
    let k = &o.kinematic;
    [
        s.t,
        p.x,
        p.y,
        p.theta,
        p.v,
        p.omega,
        r.x,
        r.y,
        r.theta,
        k.xe,
        k.ye,
        k.theta_e,
        o.ve,
        o.omega_e,
        o.tau[0],
        o.tau[1],
        o.estimate[0],
        o.estimate[1],
    ]
}

/// Writes `samples` as CSV.
pub fn write(out: &mut impl Write, samples: &[Step]) -> std::io::Result<()> {
    writeln!(out, "{HEADER}")?;
    for s in samples {
        let cells: Vec<String> = row(s).iter().map(|v| format!("{v:e}")).collect();
        writeln!(out, "{}", cells.join(","))?;
    }
    Ok(())
}
