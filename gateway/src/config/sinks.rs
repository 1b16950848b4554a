//! The sinks' sections of the config file: `[recording]` and `[foxglove]`.

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::Deserialize;

/// `[recording]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// Record at all.
    pub enabled: bool,
    /// The directory the files go to (created if missing).
    pub dir: PathBuf,
    /// The most the directory's recordings may take, bytes.
    pub max_bytes: u64,
    /// The most files kept.
    pub max_files: usize,
}

/// `[foxglove]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveConfig {
    /// Serve at all.
    pub enabled: bool,
    /// Listen address (Foxglove's default is 127.0.0.1:8765).
    pub bind: SocketAddr,
    /// Rate of `/telemetry`, Hz.
    pub rate_hz: f64,
    /// Serve a non-loopback address although the server has no authentication (read-only
    /// telemetry to anyone who can reach it).
    #[serde(default)]
    pub allow_network: bool,
}
