//! Errors on the wire: JSON `{error, detail, field}` (HTTP, Zenoh `errors`), and the HTTP
//! status of each [`ServiceError`].

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::service::ServiceError;
use crate::service::params::ParamError;

/// The body of every error response.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// A stable machine-readable code, e.g. `invalid_request`.
    pub error: &'static str,
    /// What was wrong, for a person.
    pub detail: String,
    /// The offending field (`points[3].x_m`), or null.
    pub field: Option<String>,
}

/// An error response.
#[derive(Debug, Clone)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// Body.
    pub body: ErrorBody,
}

impl ApiError {
    /// An error with a status, a code and a detail.
    pub fn new(status: StatusCode, error: &'static str, detail: impl Into<String>) -> Self {
        ApiError { status, body: ErrorBody { error, detail: detail.into(), field: None } }
    }

    /// The same error naming a field.
    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        let f = field.into();
        self.body.field = (!f.is_empty()).then_some(f);
        self
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, Json(self.body)).into_response()
    }
}

/// The HTTP status of each refusal of the command service.
fn status(e: &ServiceError) -> StatusCode {
    match e {
        ServiceError::InvalidRequest { .. }
        | ServiceError::Unplannable { .. }
        | ServiceError::PlanningBudget
        | ServiceError::InvalidSetpoint(_) => StatusCode::UNPROCESSABLE_ENTITY,
        ServiceError::Param(ParamError::Unsafe { .. }) => StatusCode::CONFLICT,
        ServiceError::Param(_) => StatusCode::UNPROCESSABLE_ENTITY,
        ServiceError::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
        ServiceError::StartTooFar(_) | ServiceError::Refused(_) | ServiceError::QueueFull => {
            StatusCode::CONFLICT
        }
        ServiceError::Busy(_) | ServiceError::Unresponsive => StatusCode::SERVICE_UNAVAILABLE,
        ServiceError::NoTrajectory => StatusCode::NOT_FOUND,
    }
}

impl From<&ServiceError> for ErrorBody {
    fn from(e: &ServiceError) -> Self {
        ErrorBody { error: e.code(), detail: e.to_string(), field: e.field().map(Into::into) }
    }
}

impl From<ServiceError> for ApiError {
    fn from(e: ServiceError) -> Self {
        ApiError { status: status(&e), body: ErrorBody::from(&e) }
    }
}
