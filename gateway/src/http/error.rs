//! The HTTP face of the command service's errors: a status for each [`ServiceError`], the
//! JSON body, and what an HTTP client does about a refusal.

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

use crate::core::refusal::Remedy;
use crate::service::ServiceError;
use crate::service::error_body::ErrorBody;
use crate::service::params::ParamError;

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

impl From<ServiceError> for ApiError {
    fn from(e: ServiceError) -> Self {
        let mut body = ErrorBody::from(&e);
        body.detail.push_str(advice(e.remedy()));
        ApiError { status: status(&e), body }
    }
}

/// What an HTTP client does about a refusal.
fn advice(remedy: Remedy) -> &'static str {
    match remedy {
        Remedy::Reset => ": POST /v1/reset first",
        Remedy::Arm => ": arm first (POST /v1/arm)",
        Remedy::Retry => "; retry when the vehicle reports",
        Remedy::DriveSettings => "; see docs/gateway.md, \"Drive settings the gateway expects\"",
        Remedy::WaitThenReset => ": wait for the stop, then POST /v1/reset",
        Remedy::Nothing => "",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::refusal::{Action, Refusal};
    use crate::core::supervisor::Mode;

    #[test]
    fn an_http_client_is_told_what_to_post() {
        let latched = Refusal::Latched { action: Action::Arm, mode: Mode::EStopped };
        let e = ApiError::from(ServiceError::Refused(latched));
        assert_eq!(e.status, StatusCode::CONFLICT);
        assert_eq!(e.body.detail, "cannot arm while EStopped: POST /v1/reset first");
        let e = ApiError::from(ServiceError::Refused(Refusal::AlreadyDisarmed));
        assert_eq!(e.body.detail, "cannot disarm while Disarmed: already disarmed");
    }
}
