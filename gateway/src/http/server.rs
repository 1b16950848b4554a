//! The HTTP server's connections: hyper's HTTP/1.1, over TLS when `http.tls` is set, with
//! a header timeout (which also ends a keep-alive connection idle that long, and bounds the
//! TLS handshake), a cap on open connections, and a reserve past the cap on which only
//! `POST /v1/estop`, `/healthz` and `/metrics` are served, one request per connection,
//! with a head due within [`RESERVE_HEADER_TIMEOUT`]. However many idle connections a client
//! holds open, the e-stop and a watchdog's health check still get through; past the reserve
//! a connection is closed at once, so the process never runs out of descriptors. Each
//! request carries its peer address (`ConnectInfo`) for the rate limit.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::extract::{ConnectInfo, Request};
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use hyper_util::server::graceful::{GracefulShutdown, Watcher};
use hyper_util::service::TowerToHyperService;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::TcpListener;
use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};
use tokio_rustls::TlsAcceptor;
use tower::ServiceExt;

/// How many connections, and how long a client may take to send a request's head.
#[derive(Debug, Clone, Copy)]
pub struct ConnectionLimits {
    /// Connections served the whole API.
    pub max_connections: usize,
    /// Connections past that on which only the e-stop, health and metrics are served.
    pub reserved_connections: usize,
    /// Time to send a request's head, and the longest idle keep-alive.
    pub header_timeout: Duration,
}

/// How long open connections (telemetry streams, teleop) get to finish at shutdown.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(2);

/// The longest a reserved connection may wait for its request head: a client holding the
/// reserve idle gives it up this soon (or `header_timeout` when that is shorter).
pub const RESERVE_HEADER_TIMEOUT: Duration = Duration::from_secs(1);

/// One accepted connection's settings.
struct Connection {
    router: Router,
    permit: OwnedSemaphorePermit,
    keep_alive: bool,
    header_timeout: Duration,
    peer: SocketAddr,
}

impl Connection {
    async fn serve(
        self,
        io: impl AsyncRead + AsyncWrite + Unpin + Send + 'static,
        watcher: Watcher,
    ) {
        let mut builder = auto::Builder::new(TokioExecutor::new()).http1_only();
        builder
            .http1()
            .timer(TokioTimer::new())
            .header_read_timeout(self.header_timeout)
            .keep_alive(self.keep_alive);
        let peer = self.peer;
        let service = self.router.map_request(move |mut request: Request<_>| {
            request.extensions_mut().insert(ConnectInfo(peer));
            request
        });
        let connection = builder
            .serve_connection_with_upgrades(TokioIo::new(io), TowerToHyperService::new(service));
        if let Err(e) = watcher.watch(connection).await {
            tracing::debug!(error = %e, "HTTP connection ended with an error");
        }
        drop(self.permit);
    }
}

/// Serves `api` on `listener` within `limits`, `reserve` on the reserved connections, over
/// TLS with the latest of `tls` when given, until `shutdown` completes.
pub async fn serve(
    listener: TcpListener,
    api: Router,
    reserve: Router,
    limits: ConnectionLimits,
    tls: Option<watch::Receiver<TlsAcceptor>>,
    shutdown: impl Future<Output = ()>,
) {
    let open = Arc::new(Semaphore::new(limits.max_connections));
    let spare = Arc::new(Semaphore::new(limits.reserved_connections));
    let graceful = GracefulShutdown::new();
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(e) => {
                    // Out of descriptors or memory: wait for connections to close.
                    tracing::warn!(error = %e, "accepting an HTTP connection failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let connection = match open.clone().try_acquire_owned() {
            Ok(permit) => Connection {
                router: api.clone(),
                permit,
                keep_alive: true,
                header_timeout: limits.header_timeout,
                peer,
            },
            Err(_) => match spare.clone().try_acquire_owned() {
                Ok(permit) => Connection {
                    router: reserve.clone(),
                    permit,
                    keep_alive: false,
                    header_timeout: limits.header_timeout.min(RESERVE_HEADER_TIMEOUT),
                    peer,
                },
                Err(_) => continue, // dropping the stream closes it
            },
        };
        let watcher = graceful.watcher();
        let acceptor = tls.as_ref().map(|tls| tls.borrow().clone());
        tokio::spawn(async move {
            let Some(acceptor) = acceptor else {
                return connection.serve(stream, watcher).await;
            };
            match tokio::time::timeout(connection.header_timeout, acceptor.accept(stream)).await {
                Ok(Ok(stream)) => connection.serve(stream, watcher).await,
                Ok(Err(e)) => tracing::debug!(%peer, error = %e, "TLS handshake failed"),
                Err(_) => tracing::debug!(%peer, "TLS handshake timed out"),
            }
        });
    }
    if tokio::time::timeout(SHUTDOWN_GRACE, graceful.shutdown()).await.is_err() {
        tracing::info!("HTTP connections still open at shutdown were closed");
    }
}
