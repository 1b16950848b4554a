//! The whole-body deadline: a request's body is read in full within `http.body_timeout_s`
//! of its head, or the request is answered 408 and its connection freed. A per-read timeout
//! would let a client trickle one byte a second forever; this one counts from the start.
//! Bodies past `http.body_limit_bytes` are cut off at the limit with 413.

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::StatusCode;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use futures::StreamExt;

use crate::http::BodyLimits;
use crate::http::error::ApiError;

/// Why a body was not read.
enum Cut {
    TooLarge,
    Broken(axum::Error),
}

async fn read_within_limit(body: Body, limit: usize) -> Result<Vec<u8>, Cut> {
    let mut frames = body.into_data_stream();
    let mut bytes = Vec::new();
    while let Some(frame) = frames.next().await {
        let frame = frame.map_err(Cut::Broken)?;
        if bytes.len() + frame.len() > limit {
            return Err(Cut::TooLarge);
        }
        bytes.extend_from_slice(&frame);
    }
    Ok(bytes)
}

/// The axum middleware: reads the body within the deadline, then hands it on whole.
pub async fn body_deadline(
    State(limits): State<BodyLimits>,
    request: Request,
    next: Next,
) -> Response {
    let (parts, body) = request.into_parts();
    let cut = |status, error, detail: String| ApiError::new(status, error, detail).into_response();
    match tokio::time::timeout(limits.timeout, read_within_limit(body, limits.bytes)).await {
        Ok(Ok(bytes)) => next.run(Request::from_parts(parts, Body::from(bytes))).await,
        Ok(Err(Cut::TooLarge)) => cut(
            StatusCode::PAYLOAD_TOO_LARGE,
            "body_too_large",
            format!("the body is larger than http.body_limit_bytes ({} bytes)", limits.bytes),
        ),
        Ok(Err(Cut::Broken(e))) => {
            cut(StatusCode::BAD_REQUEST, "bad_body", format!("reading the body failed: {e}"))
        }
        Err(_) => {
            tracing::warn!(path = parts.uri.path(), "a request body was cut off at its deadline");
            let detail = format!(
                "the body did not arrive whole within http.body_timeout_s ({} s)",
                limits.timeout.as_secs_f64()
            );
            cut(StatusCode::REQUEST_TIMEOUT, "body_timeout", detail)
        }
    }
}
