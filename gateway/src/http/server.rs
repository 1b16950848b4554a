//! The HTTP server's connections: hyper's HTTP/1.1 with a header timeout (which also ends
//! a keep-alive connection idle that long), a cap on open connections, and a reserve past
//! the cap on which only the e-stop is served, one request per connection. However many
//! connections a client holds open, `POST /v1/estop` still gets through; past the reserve
//! a connection is closed at once, so the process never runs out of descriptors.

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;

/// How many connections, and how long a client may take to send a request's head.
#[derive(Debug, Clone, Copy)]
pub struct ConnectionLimits {
    /// Connections served the whole API.
    pub max_connections: usize,
    /// Connections past that on which only the e-stop is served.
    pub reserved_connections: usize,
    /// Time to send a request's head, and the longest idle keep-alive.
    pub header_timeout: Duration,
}

/// How long open connections (telemetry streams, teleop) get to finish at shutdown.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(2);

/// Serves `api` on `listener` within `limits`, `reserve` on the reserved connections, until
/// `shutdown` completes.
pub async fn serve(
    listener: TcpListener,
    api: Router,
    reserve: Router,
    limits: ConnectionLimits,
    shutdown: impl Future<Output = ()>,
) {
    let open = Arc::new(Semaphore::new(limits.max_connections));
    let spare = Arc::new(Semaphore::new(limits.reserved_connections));
    let graceful = GracefulShutdown::new();
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                Err(e) => {
                    // Out of descriptors or memory: wait for connections to close.
                    tracing::warn!(error = %e, "accepting an HTTP connection failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let (router, permit, keep_alive) = match open.clone().try_acquire_owned() {
            Ok(permit) => (api.clone(), permit, true),
            Err(_) => match spare.clone().try_acquire_owned() {
                Ok(permit) => (reserve.clone(), permit, false),
                Err(_) => continue, // dropping the stream closes it
            },
        };
        let watcher = graceful.watcher();
        let header_timeout = limits.header_timeout;
        tokio::spawn(async move {
            let mut builder = auto::Builder::new(TokioExecutor::new()).http1_only();
            builder
                .http1()
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout)
                .keep_alive(keep_alive);
            let io = TokioIo::new(stream);
            let connection =
                builder.serve_connection_with_upgrades(io, TowerToHyperService::new(router));
            if let Err(e) = watcher.watch(connection).await {
                tracing::debug!(error = %e, "HTTP connection ended with an error");
            }
            drop(permit);
        });
    }
    if tokio::time::timeout(SHUTDOWN_GRACE, graceful.shutdown()).await.is_err() {
        tracing::info!("HTTP connections still open at shutdown were closed");
    }
}
