//! The simulator behind `ugv-sim`: scenarios from `configs/paper/`, closed-loop runs, the
//! paper's Table 4 and Figures 4–12, and the integrator accuracy comparison. The control
//! itself is `ugv-control`'s; this crate adds files, tables and pictures.

pub mod accuracy;
pub mod cli;
pub mod csv_out;
pub mod figures;
pub mod mcap_out;
pub mod run;
pub mod scenario;
pub mod table4;
