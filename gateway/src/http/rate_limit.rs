//! The per-client request rate (`http.rate_limit`): a token bucket per peer address (GCRA,
//! from `governor`) on the requests that cost the gateway work, planning a trajectory
//! (`POST /v1/trajectories`, dry runs included) and opening a teleop session. Past the
//! bucket a request gets 429 with `Retry-After`, so one client cannot take the whole
//! planning pool while the others wait.
//!
//! The key is the peer's IP address and, where `http.token` is set, whether the request
//! carries it: behind one address (a NAT, a shared station) the operator's bucket is not the
//! one an unauthenticated flood drains. A wrong token counts as none, so no made-up token
//! buys a fresh bucket. Reads, the e-stop and mode changes are never limited.

use std::net::{IpAddr, SocketAddr};
use std::num::NonZeroU32;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{ConnectInfo, Query, Request, State};
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use governor::clock::{Clock, DefaultClock};
use governor::middleware::NoOpMiddleware;
use governor::state::keyed::DefaultKeyedStateStore;
use governor::{Quota, RateLimiter};

use crate::config::RateLimitConfig;
use crate::http::error::ApiError;
use crate::http::{App, TeleopQuery, authorize};

/// Buckets kept before the full ones are forgotten (a full bucket is a fresh one).
const KEPT_CLIENTS: usize = 4096;

/// Who a bucket is for: an address, and whether the request carried the configured token.
type Client = (IpAddr, bool);

/// One token bucket per client.
pub struct RateLimit<C: Clock = DefaultClock> {
    buckets: RateLimiter<Client, DefaultKeyedStateStore<Client>, C, NoOpMiddleware<C::Instant>>,
    clock: C,
}

impl RateLimit {
    /// Buckets of `config` on the monotonic clock.
    pub fn new(config: &RateLimitConfig) -> Self {
        Self::with_clock(config, DefaultClock::default())
    }
}

impl<C: Clock + Clone> RateLimit<C> {
    /// Buckets of `config` on `clock` (a fake one in tests).
    pub fn with_clock(config: &RateLimitConfig, clock: C) -> Self {
        let burst = NonZeroU32::new(config.burst.max(1)).unwrap_or(NonZeroU32::MIN);
        let period = Duration::from_secs_f64(1.0 / config.requests_per_s);
        let quota = Quota::with_period(period)
            .unwrap_or_else(|| Quota::per_second(NonZeroU32::MAX))
            .allow_burst(burst);
        RateLimit { buckets: RateLimiter::dashmap_with_clock(quota, clock.clone()), clock }
    }

    /// Takes a token for `client`, or says how long until one is there.
    pub fn take(&self, client: Client) -> Result<(), Duration> {
        if self.buckets.len() > KEPT_CLIENTS {
            self.buckets.retain_recent();
        }
        self.buckets.check_key(&client).map_err(|no| no.wait_time_from(self.clock.now()))
    }
}

fn limited(method: &Method, path: &str) -> bool {
    (method == Method::POST && path == "/v1/trajectories")
        || (method == Method::GET && path == "/v1/teleop")
}

/// The axum middleware around [`RateLimit::take`]; the server puts the peer address on each
/// request as `ConnectInfo`.
pub async fn rate_limit(
    State((limit, app)): State<(Arc<RateLimit>, Arc<App>)>,
    request: Request,
    next: Next,
) -> Response {
    let peer = request.extensions().get::<ConnectInfo<SocketAddr>>().map(|c| c.0.ip());
    let (Some(peer), true) = (peer, limited(request.method(), request.uri().path())) else {
        return next.run(request).await;
    };
    let query_token =
        Query::<TeleopQuery>::try_from_uri(request.uri()).ok().and_then(|q| q.0.token);
    let authenticated =
        app.token.is_some() && authorize(&app, request.headers(), query_token.as_deref()).is_ok();
    match limit.take((peer, authenticated)) {
        Ok(()) => next.run(request).await,
        Err(wait) => {
            let seconds = wait.as_secs_f64().ceil().max(1.0);
            tracing::debug!(%peer, path = request.uri().path(), "rate-limited");
            let detail =
                format!("{peer} sent more than http.rate_limit allows; retry in {seconds:.0} s");
            let mut response = ApiError::new(StatusCode::TOO_MANY_REQUESTS, "rate_limited", detail)
                .into_response();
            response.headers_mut().insert(header::RETRY_AFTER, (seconds as u64).into());
            response
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use governor::clock::FakeRelativeClock;

    #[test]
    fn each_client_gets_its_burst_then_its_rate() {
        let clock = FakeRelativeClock::default();
        let config = RateLimitConfig { requests_per_s: 2.0, burst: 3 };
        let limit = RateLimit::with_clock(&config, clock.clone());
        let (flood, calm): (IpAddr, IpAddr) =
            ("10.0.0.1".parse().unwrap(), "10.0.0.2".parse().unwrap());
        let (flood, calm) = ((flood, false), (calm, false));
        for _ in 0..3 {
            assert_eq!(limit.take(flood), Ok(()));
        }
        let wait = limit.take(flood).unwrap_err();
        assert!((wait.as_secs_f64() - 0.5).abs() < 1e-6, "{wait:?}");
        assert_eq!(limit.take(calm), Ok(()), "another client has its own bucket");
        assert_eq!(limit.take((flood.0, true)), Ok(()), "the token holder there has its own");
        clock.advance(Duration::from_millis(499));
        assert!(limit.take(flood).is_err());
        clock.advance(Duration::from_millis(1));
        assert_eq!(limit.take(flood), Ok(()), "a token every 0.5 s");
        assert!(limit.take(flood).is_err());
        clock.advance(Duration::from_secs(10));
        for _ in 0..3 {
            assert_eq!(limit.take(flood), Ok(()), "the bucket refills up to its burst");
        }
        assert!(limit.take(flood).is_err());
    }

    #[test]
    fn only_planning_and_teleop_are_limited() {
        assert!(limited(&Method::POST, "/v1/trajectories"));
        assert!(limited(&Method::GET, "/v1/teleop"));
        for (m, p) in [
            (Method::POST, "/v1/estop"),
            (Method::GET, "/v1/state"),
            (Method::POST, "/v1/arm"),
            (Method::GET, "/healthz"),
        ] {
            assert!(!limited(&m, p), "{m} {p}");
        }
    }
}
