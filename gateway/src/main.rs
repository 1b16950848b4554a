//! `ugv-gateway [--config FILE] [--params-file FILE] [--check-config FILE]`: starts the
//! gateway (by default on `configs/sim.toml`, the embedded simulator) or only validates a
//! configuration file.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use ugv_backend::WireTap;
use ugv_can_backend::{
    CanBackend, CanSettings, CanopenDrives, CanopenSettings, Drives, Geometry, OdriveDrives,
};
use ugv_control::{ControlLaw, Disturbance, State};
use ugv_embedded_sim::{EmbeddedSim, SimSettings};
use ugv_gateway::config::{BackendConfig, Config};
use ugv_gateway::core::handoff::Shared;
use ugv_gateway::service::Service;
use ugv_gateway::service::identify::{IdentifyReport, parse_request};
use ugv_gateway::service::params::{self, Params};
use ugv_gateway::service::parts::{self, Parts};
use ugv_gateway::sinks::log_budget;
use ugv_gateway::{core::runtime, http, service::telemetry};
use ugv_mavlink::{MavlinkBackend, MavlinkSettings};
use ugv_planner::Bounds;

#[derive(Parser)]
#[command(
    version,
    about = "The rover gateway: trajectories in, dual-loop adaptive control, torques out"
)]
struct Cli {
    /// Configuration file.
    #[arg(long, default_value = "configs/sim.toml", global = true)]
    config: PathBuf,
    /// Instead of serving until stopped: a one-off job, then exit.
    #[command(subcommand)]
    job: Option<Job>,
    /// Validate this configuration file and exit (0 when valid).
    #[arg(long, value_name = "FILE", conflicts_with = "config")]
    check_config: Option<PathBuf>,
    /// Keep parameter changes (PATCH /v1/params, MAVLink PARAM_SET) in this JSON file: read
    /// at start over the config's values, rewritten on each change. Without it nothing is
    /// saved.
    #[arg(long, value_name = "FILE")]
    params_file: Option<PathBuf>,
    /// Test hook: `stall:T` or `panic:T` makes the control thread stall or panic T s after
    /// the start (for tests of /healthz, the systemd watchdog and the exit status).
    #[arg(long, value_name = "WHAT:T", hide = true, value_parser = injection)]
    inject: Option<runtime::Injection>,
    /// Test hook: each named part (`gcs-rx`, `foxglove`, `embedded-sim`, …) panics once,
    /// when it first starts or, with `:SECONDS`, that long after the start (for tests of the
    /// supervision of parts).
    #[arg(long, value_name = "PART[:S],…", hide = true, value_delimiter = ',')]
    inject_panic: Vec<String>,
}

/// A one-off job of a gateway that otherwise runs as configured (HTTP and all).
#[derive(clap::Subcommand, Clone)]
enum Job {
    /// Identify the rover: once it is armed and at rest, drive the bounded excitation
    /// manoeuvre (about 30 s within `--room-m` of where it stands), fit its mass, yaw inertia
    /// and wheel friction, print them and the `[vehicle]` section, then exit (1 on an abort).
    Identify {
        /// Free room around the rover, m: it stays within this distance of its start.
        #[arg(long, default_value_t = 1.5)]
        room_m: f64,
        /// Arm the rover first (else wait up to a minute for an operator to arm it).
        #[arg(long)]
        arm: bool,
        /// Also write the `[vehicle]` section to this file.
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
    },
}

fn injection(s: &str) -> Result<runtime::Injection, String> {
    let (what, t) = s.split_once(':').ok_or("expected stall:T or panic:T")?;
    let after_s: f64 = t.parse().map_err(|_| format!("{t:?} is not a number of seconds"))?;
    match what {
        "stall" => Ok(runtime::Injection::Stall { after_s }),
        "panic" => Ok(runtime::Injection::Panic { after_s }),
        _ => Err(format!("{what:?}: expected stall or panic")),
    }
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    ugv_backend::panic_once_in(cli.inject_panic.iter().map(String::as_str))
        .map_err(|e| anyhow::anyhow!("--inject-panic {e}"))?;
    if let Some(path) = cli.check_config {
        let config = Config::load(&path)?;
        for w in config.warnings() {
            println!("{}: warning: {w}", path.display());
        }
        println!("{}: ok", path.display());
        return Ok(());
    }
    let mut config = Config::load(&cli.config)?;
    init_log(&config)?;
    if let Some(path) = &cli.params_file {
        let changes =
            params::load(path).with_context(|| format!("--params-file {}", path.display()))?;
        let saved = Params::new(config.clone(), None)
            .candidate(&changes)
            .with_context(|| format!("--params-file {}", path.display()))?;
        config.set_tunables(&saved);
    }
    tokio::runtime::Builder::new_multi_thread().enable_all().build()?.block_on(serve(
        config,
        cli.params_file,
        cli.inject,
        cli.job,
    ))
}

/// Runs `job` on the started gateway's `service`.
async fn run_job(job: Job, service: Arc<Service>) -> anyhow::Result<()> {
    let Job::Identify { room_m, arm, out } = job;
    let armed = |s: &Arc<Service>| {
        (*s.hub.latest.borrow())
            .is_some_and(|t| t.mode == ugv_gateway::core::supervisor::Mode::Armed)
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while !armed(&service) {
        if tokio::time::Instant::now() > deadline {
            anyhow::bail!("identify: the rover was not armed within 60 s (pass --arm to arm it)");
        }
        if arm {
            // Refused until the vehicle has reported a state: retried.
            let _ = service.command(ugv_gateway::service::ModeCommand::Arm).await;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let request = parse_request(serde_json::json!({ "room_m": room_m }))?;
    let geometry = service.params.vehicle();
    let fitted = service.identify(&request, &geometry).await?;
    let report = IdentifyReport::new(&fitted, &geometry);
    println!("{}", serde_json::to_string_pretty(&report)?);
    println!("{}", report.vehicle_toml);
    if let Some(path) = out {
        std::fs::write(&path, &report.vehicle_toml)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

async fn serve(
    config: Config,
    params_file: Option<PathBuf>,
    inject: Option<runtime::Injection>,
    job: Option<Job>,
) -> anyhow::Result<()> {
    let recording = config.recording.as_ref().filter(|r| r.enabled);
    let (tap, wire) = match recording {
        Some(_) => {
            let (tap, inbox) = WireTap::bounded(ugv_gateway::sinks::recording::WIRE_QUEUE);
            (tap, Some(inbox))
        }
        None => (WireTap::off(), None),
    };
    for w in config.warnings() {
        tracing::warn!("{w}");
    }
    // Before the back end's threads start: a panic there is counted against them.
    let parts = Parts::new();
    parts::install_panic_hook(parts.clone());
    for name in vital_threads(&config.backend) {
        parts::vital(&parts, name);
    }
    let backend = open_backend(&config, tap)?;
    let backend_name = backend.name();
    let shared = Shared::new();
    let l = &config.limits;
    let settings = runtime::Settings {
        rate_hz: config.control.rate_hz,
        law: ControlLaw::new(config.vehicle, config.gains(), config.control.law)?,
        initial_estimate: config.control.initial_estimate_nm,
        estimate_bound_nm: config.control.estimate_bound_nm,
        max_wheel_torque_nm: l.max_wheel_torque_nm,
        max_torque_slew_nm_per_s: l.max_torque_slew_nm_per_s,
        state_timeout_s: l.state_timeout_s,
        teleop: l.teleop,
        path_speed_mps: config.tunables().path_speed_mps,
        watch: l.watch_limits(),
        max_start_offset_m: l.max_start_offset_m,
        inject,
    };
    let control =
        runtime::spawn(backend, settings, shared.clone()).context("starting the control thread")?;
    if let Some(p) = config.control.realtime_priority {
        runtime::make_realtime(&control, p).map_err(|e| {
            anyhow::anyhow!(
                "control.realtime_priority = {p}: the kernel refused SCHED_FIFO ({e}); run as \
                 root, grant CAP_SYS_NICE or an rtprio limit, or remove the setting"
            )
        })?;
        tracing::info!(priority = p, "control thread on SCHED_FIFO");
    }
    let hub = telemetry::spawn(shared.clone(), config.control.rate_hz, parts);
    let service = Service::new(
        shared.clone(),
        hub,
        Bounds { envelope: l.planner_envelope(), ..Bounds::default() },
        l.max_start_offset_m,
        Params::new(config.clone(), params_file),
        config.operator_failsafe,
    );
    service.spawn_operator_watch();
    let schemas = ugv_gateway::sinks::schemas::Schemas::of_api_document(&http::api_document());
    let recorder = match recording {
        Some(r) => {
            let ros2 = config.ros2.as_ref().filter(|_| config.zenoh.enabled);
            let recorder = ugv_gateway::sinks::recording::start(
                r,
                &config.robot_id,
                ros2,
                &service.hub,
                wire,
                schemas.clone(),
            )?;
            tracing::info!(dir = %r.dir.display(), "recording every arming to MCAP");
            Some(recorder)
        }
        _ => None,
    };
    let foxglove = match &config.foxglove {
        Some(f) if f.enabled => {
            let live = ugv_gateway::sinks::foxglove::start(f, &service.hub, schemas).await?;
            tracing::info!("Foxglove live on ws://{}:{}", f.bind.ip(), live.port());
            Some(live)
        }
        _ => None,
    };
    let app = http::App::new(service.clone(), config.http.token.clone());
    let zenoh = if config.zenoh.enabled {
        let public = ugv_gateway::zenoh::PublicConfig {
            robot_id: &config.robot_id,
            control: &config.control,
            vehicle: &config.vehicle,
            limits: &config.limits,
        };
        let link = ugv_gateway::zenoh::start(
            &config.zenoh,
            &config.robot_id,
            service.clone(),
            serde_json::to_string(&public)?,
            config.http.body_limit_bytes,
            config.ros2.as_ref(),
        )
        .await?;
        tracing::info!("Zenoh session open");
        Some(link)
    } else {
        if config.ros2.is_some() {
            tracing::warn!("[ros2] is off: it runs on Zenoh, and zenoh.enabled = false");
        }
        None
    };
    if let Some(gcs) = &config.ground_station {
        ugv_gateway::gcs::start(gcs, service.clone(), tokio::runtime::Handle::current())
            .with_context(|| format!("opening the ground-station link {}", gcs.link.address))?;
        tracing::info!("ground-station link on {}", gcs.link.address);
    }
    let h = &config.http;
    let tls = match &h.tls {
        Some(t) => Some(http::tls::reloading(t.clone()).context("loading http.tls")?),
        None => None,
    };
    let listener = tokio::net::TcpListener::bind(h.bind)
        .await
        .with_context(|| format!("binding {}", h.bind))?;
    let addr = listener.local_addr()?;
    tracing::info!(
        robot_id = %config.robot_id,
        backend = backend_name,
        law = config.control.law.name(),
        rate_hz = config.control.rate_hz,
        "gateway up: HTTP on {}://{addr}, Zenoh key prefix ugv/{}/{}",
        if tls.is_some() { "https" } else { "http" },
        config.robot_id,
        if zenoh.is_some() { "" } else { " (Zenoh disabled)" }
    );
    if !h.bind.ip().is_loopback() && h.token.is_none() {
        tracing::warn!(bind = %h.bind, "serving the network without a token (http.allow_unauthenticated_network)");
    }
    if !h.bind.ip().is_loopback() && tls.is_none() {
        tracing::warn!(bind = %h.bind, "serving the network in plain text (http.allow_plaintext_network)");
    }
    let doors = http::Doors {
        guard: ugv_gateway::http::guard::Guard {
            hosts: h.allowed_hosts.clone(),
            origins: h.allowed_origins.clone(),
            any_origin: h.cors_any_origin,
        },
        rate: std::sync::Arc::new(http::rate_limit::RateLimit::new(&h.rate_limit)),
        body: http::BodyLimits {
            bytes: h.body_limit_bytes,
            timeout: Duration::from_secs_f64(h.body_timeout_s),
        },
    };
    let api = http::router(app.clone(), &doors);
    let reserve = http::reserve_router(app, &doors);
    let limits = ugv_gateway::http::server::ConnectionLimits {
        max_connections: h.max_connections,
        reserved_connections: h.reserved_connections,
        header_timeout: Duration::from_secs_f64(h.header_timeout_s),
    };
    ugv_gateway::sinks::systemd::ready();
    ugv_gateway::sinks::systemd::spawn_watchdog(shared.clone())
        .context("starting the systemd watchdog")?;
    // The control thread only ends on its own by a panic: then the whole gateway stops.
    let (ended_tx, mut ended) = tokio::sync::watch::channel(None::<Result<(), String>>);
    std::thread::spawn(move || {
        let result = control.join().unwrap_or_else(|_| Err("a panic".into()));
        let _ = ended_tx.send(Some(result));
    });
    let mut ended_early = ended.clone();
    let (job_done, job_result) = tokio::sync::oneshot::channel();
    let job = job.map(|job| {
        let service = service.clone();
        tokio::spawn(async move {
            let _ = job_done.send(run_job(job, service).await);
        })
    });
    let job_result = async move {
        match job {
            Some(_) => job_result.await.unwrap_or_else(|_| Err(anyhow::anyhow!("the job ended"))),
            None => std::future::pending().await,
        }
    };
    let (job_tx, job_rx) = tokio::sync::oneshot::channel();
    let shutdown = async move {
        tokio::select! {
            () = shutdown_signal() => {},
            _ = ended_early.wait_for(Option::is_some) => {},
            result = job_result => { let _ = job_tx.send(result); },
        }
    };
    ugv_gateway::http::server::serve(listener, api, reserve, limits, tls, shutdown).await;
    ugv_gateway::sinks::systemd::stopping();
    let died = ended.borrow().is_some();
    tracing::info!("shutting down: zero torque, disarm");
    if let Some(link) = zenoh {
        link.close().await;
    }
    shared.running.store(false, Ordering::Release);
    let joined = ended.wait_for(Option::is_some).await.ok().and_then(|r| r.clone());
    while let Some(t) = shared.transitions.pop() {
        tracing::info!(from = ?t.from, to = ?t.to, reason = ?t.reason, "mode change");
    }
    drop(recorder); // finishes the open file
    drop(foxglove);
    if let Ok(result) = job_rx.await {
        result?;
    }
    match joined {
        Some(Ok(())) if !died => {
            tracing::info!("stopped");
            Ok(())
        }
        Some(Err(panic)) => anyhow::bail!("the control thread panicked: {panic}"),
        _ => anyhow::bail!("the control thread ended unexpectedly"),
    }
}

/// A single-threaded Tokio runtime on a thread of its own, for a back end's receive task: a
/// frame that must stop the rover (an axis error, bus-off) or the feedback the loop runs on
/// then never waits behind HTTP or Zenoh work on the shared runtime. It lives as long as
/// the process.
fn runtime_of_its_own(name: &str) -> anyhow::Result<tokio::runtime::Handle> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let handle = runtime.handle().clone();
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || runtime.block_on(std::future::pending::<()>()))?;
    Ok(handle)
}

/// The CAN back end's settings from the config.
fn can_settings(
    config: &Config,
    iface: &str,
    nodes: [u8; 2],
    (gear_ratio, direction): (f64, [f64; 2]),
    (max_motor_torque_nm, feedback_timeout_s): (f64, f64),
) -> CanSettings {
    CanSettings {
        iface: iface.into(),
        nodes,
        geometry: Geometry {
            wheel_radius_m: config.vehicle.wheel_radius_m,
            half_wheelbase_m: config.vehicle.half_wheelbase_m,
            gear_ratio,
            direction,
        },
        max_motor_torque_nm,
        feedback_timeout_s,
    }
}

/// The CAN back end over `drives`, its receive task on a runtime of its own.
fn open_can<D: Drives>(
    drives: D,
    settings: CanSettings,
    tap: WireTap,
) -> anyhow::Result<Box<dyn ugv_backend::Backend>> {
    let iface = settings.iface.clone();
    let runtime = runtime_of_its_own("can-receive")?;
    let backend = CanBackend::open(drives, settings, &runtime, tap)
        .with_context(|| format!("opening CAN interface {iface}"))?;
    Ok(Box::new(backend))
}

/// The configured back end, its raw traffic to `tap`.
/// The log: `RUST_LOG` (default `info`), within `log.max_lines_per_s`.
fn init_log(config: &Config) -> anyhow::Result<()> {
    use tracing_subscriber::prelude::*;
    let budget = std::sync::Arc::new(log_budget::LogBudget::new(
        config.log.max_lines_per_s,
        std::time::Instant::now(),
    ));
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stdout());
    tracing_subscriber::registry()
        .with(filter)
        .with(log_budget::BudgetLayer(budget.clone()))
        .with(tracing_subscriber::fmt::layer().with_ansi(ansi))
        .init();
    log_budget::spawn_reporter(budget).context("starting the log budget's reporter")
}

/// The back end's threads the state comes through (not restarted: see `service::parts`).
fn vital_threads(backend: &BackendConfig) -> &'static [&'static str] {
    match backend {
        BackendConfig::Sim(_) => &["embedded-sim"],
        BackendConfig::Mavlink(_) => &["mavlink-rx", "mavlink-tx"],
        BackendConfig::OdriveCan(_) | BackendConfig::Cia402Can(_) => &["can-receive"],
    }
}

fn open_backend(config: &Config, tap: WireTap) -> anyhow::Result<Box<dyn ugv_backend::Backend>> {
    Ok(match &config.backend {
        BackendConfig::Sim(sim) => {
            let disturbance =
                Disturbance { before: sim.tau_d_nm, step: sim.step_time_s.zip(sim.step_tau_d_nm) };
            let (backend, _handle) = EmbeddedSim::start(SimSettings {
                vehicle: sim.vehicle.unwrap_or(config.vehicle),
                disturbance,
                initial: State { x: sim.x_m, y: sim.y_m, theta: sim.theta_rad, v: 0.0, omega: 0.0 },
                rate_hz: sim.rate_hz,
                brake_time_constant_s: sim.brake_time_constant_s,
                wheel_friction: sim.wheel_friction,
            });
            Box::new(backend)
        }
        BackendConfig::OdriveCan(c) => {
            let settings = can_settings(
                config,
                &c.iface,
                [c.right_node, c.left_node],
                (c.gear_ratio, c.direction),
                (c.max_motor_torque_nm, c.feedback_timeout_s),
            );
            let drives = OdriveDrives::new(&settings, std::time::Instant::now());
            open_can(drives, settings, tap)?
        }
        BackendConfig::Cia402Can(c) => {
            let settings = can_settings(
                config,
                &c.iface,
                [c.right_node, c.left_node],
                (c.gear_ratio, c.direction),
                (c.max_motor_torque_nm, c.feedback_timeout_s),
            );
            let canopen = CanopenSettings {
                master_node: c.master_node,
                heartbeat_ms: c.heartbeat_ms,
                drive_consumer_ms: c.drive_consumer_ms,
                drive_heartbeat_ms: c.drive_heartbeat_ms,
            };
            let drives = CanopenDrives::new(&settings, canopen, std::time::Instant::now());
            open_can(drives, settings, tap)?
        }
        BackendConfig::Mavlink(m) => {
            let profile = ugv_mavlink::Profile::parse(&m.profile)
                .with_context(|| format!("backend.profile {:?}", m.profile))?;
            Box::new(
                MavlinkBackend::open_tapped(
                    MavlinkSettings {
                        link: m.link.settings(),
                        setpoints: ugv_mavlink::Setpoints {
                            profile,
                            max_wheel_torque_nm: m.max_wheel_torque_nm,
                            cruise_speed_mps: m.cruise_speed_mps,
                            steering_horizon_s: m.steering_horizon_s,
                            target_system: m.target_system,
                            target_component: m.target_component,
                        },
                        heartbeat_timeout_s: m.heartbeat_timeout_s,
                        state_timeout_s: m.state_timeout_s,
                        ack_timeout_s: m.ack_timeout_s,
                        command_retries: m.command_retries,
                        arm_timeout_s: m.arm_timeout_s,
                        keepalive_hz: m.keepalive_hz,
                        max_setpoint_hz: m.max_setpoint_hz,
                        set_mode: m.set_mode,
                    },
                    tap,
                )
                .with_context(|| format!("opening MAVLink link {}", m.link.address))?,
            )
        }
    })
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}
