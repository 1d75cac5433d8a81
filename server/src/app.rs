//! The axum application: console files, REST API, snapshot websocket.

use crate::pipeline::{DeviceRegistry, Published};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{any, get, post};
use axum::{Json, Router};
use futures_util::{SinkExt, StreamExt};
use protocol::{
    ApiError, CatheterInfo, DeviceStatus, Health, RobotTarget, HEALTH_PATH, ROBOT_RESUME_PATH,
    ROBOT_TARGET_PATH, STREAM_PATH,
};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tower_http::services::ServeDir;
use tower_http::set_header::SetResponseHeaderLayer;

/// A client whose socket accepts nothing for this long is disconnected, so a
/// vanished browser does not hold a task forever. Shorter stalls only make
/// the client skip snapshots.
const SEND_TIMEOUT: Duration = Duration::from_secs(10);

/// Everything the handlers share.
#[derive(Clone)]
pub struct AppState {
    pub started: Instant,
    pub devices: DeviceRegistry,
    pub catheter: CatheterInfo,
    pub snapshots: watch::Receiver<Arc<Published>>,
    /// The live estimate's safe output (for the health report).
    pub estimates: watch::Receiver<Option<crate::pipeline::LiveEstimate>>,
    /// The patient robot: the rig's, or one on a serial port (`--robot`).
    pub robot: Option<devices::robot::controls::RobotControls>,
}

pub fn router(state: AppState, static_dir: &Path) -> Router {
    let console = ServeDir::new(static_dir);
    Router::new()
        .route(HEALTH_PATH, get(health))
        .route(STREAM_PATH, get(stream))
        .route(ROBOT_TARGET_PATH, post(robot_target))
        .route(ROBOT_RESUME_PATH, post(robot_resume))
        .route("/api/{*rest}", any(api_not_found))
        .fallback_service(console)
        // The console bundle is rebuilt in place; never serve a stale one.
        .layer(SetResponseHeaderLayer::overriding(
            header::CACHE_CONTROL,
            HeaderValue::from_static("no-cache"),
        ))
        .with_state(state)
}

async fn health(State(state): State<AppState>) -> Json<Health> {
    let devices = state.devices.states(Instant::now());
    let connected_devices = devices
        .iter()
        .filter(|d| d.status == DeviceStatus::Connected)
        .count();
    Json(Health {
        version: env!("CARGO_PKG_VERSION").to_string(),
        uptime_s: state.started.elapsed().as_secs_f64(),
        devices,
        connected_devices,
        catheter: state.catheter.clone(),
        estimate: state.estimates.borrow().as_ref().map(|e| e.to_wire()),
    })
}

fn api_error(status: StatusCode, error: String) -> Response {
    (status, Json(ApiError { error })).into_response()
}

/// `POST /api/v1/robot/target {"insertion_mm", "rotation_deg"}`: the robot
/// moves there (within its velocity limits), through the interlock; on the
/// rig in interactive mode only.
async fn robot_target(State(state): State<AppState>, body: axum::body::Bytes) -> Response {
    let Some(rig) = &state.robot else {
        return api_error(
            StatusCode::CONFLICT,
            "no robot: serve on the simulated rig, or with --robot PORT".into(),
        );
    };
    if !rig.interactive {
        return api_error(
            StatusCode::CONFLICT,
            "the rig runs a scripted scenario; start `cathsense serve --rig interactive` to drive it".into(),
        );
    }
    let target: RobotTarget = match serde_json::from_slice(&body) {
        Ok(t) => t,
        Err(e) => {
            return api_error(
                StatusCode::BAD_REQUEST,
                format!("body must be {{\"insertion_mm\": mm, \"rotation_deg\": deg}}: {e}"),
            )
        }
    };
    if !(target.insertion_mm.is_finite()
        && (10.0..=rig.max_insertion_mm).contains(&target.insertion_mm))
    {
        return api_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!(
                "insertion_mm: {} mm is outside [10, {}] mm",
                target.insertion_mm, rig.max_insertion_mm
            ),
        );
    }
    let max_rotation_deg = devices::robot::controls::MAX_ROTATION_DEG;
    if !(target.rotation_deg.is_finite() && target.rotation_deg.abs() <= max_rotation_deg) {
        return api_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!(
                "rotation_deg: {} deg is outside [-{max_rotation_deg}, {max_rotation_deg}] deg",
                target.rotation_deg
            ),
        );
    }
    rig.target.set(devices::robot::controls::RobotCommand {
        insertion_mm: target.insertion_mm,
        rotation_deg: target.rotation_deg,
    });
    Json(target).into_response()
}

/// `POST /api/v1/robot/resume`: the operator releases the insertion
/// interlock; refused while its cause persists.
async fn robot_resume(State(state): State<AppState>) -> Response {
    let Some(rig) = &state.robot else {
        return api_error(
            StatusCode::CONFLICT,
            "no robot: serve on the simulated rig, or with --robot PORT".into(),
        );
    };
    let result = rig.safety.lock().expect("safety lock").resume();
    match result {
        Ok(()) => Json(serde_json::json!({"held": null})).into_response(),
        Err(cause) => api_error(
            StatusCode::CONFLICT,
            format!("insertion stays held: {cause}"),
        ),
    }
}

async fn api_not_found(uri: axum::http::Uri) -> Response {
    (
        StatusCode::NOT_FOUND,
        Json(ApiError {
            error: format!("no such endpoint: {}", uri.path()),
        }),
    )
        .into_response()
}

async fn stream(ws: WebSocketUpgrade, State(state): State<AppState>) -> Response {
    let snapshots = state.snapshots.clone();
    ws.on_upgrade(move |socket| send_snapshots(socket, snapshots))
}

/// Sends the current snapshot, then the newest one each time it changes.
/// While a send is pending the client simply misses the snapshots published
/// meanwhile: the watch channel holds only the latest.
async fn send_snapshots(socket: WebSocket, mut snapshots: watch::Receiver<Arc<Published>>) {
    let (mut sink, mut incoming) = socket.split();
    let mut next = Some(snapshots.borrow_and_update().clone());
    loop {
        if let Some(published) = next.take() {
            match tokio::time::timeout(
                SEND_TIMEOUT,
                sink.send(Message::Text(published.json.clone())),
            )
            .await
            {
                Ok(Ok(())) => {}
                Ok(Err(_)) => return,
                Err(_) => {
                    tracing::info!(
                        "dropping a websocket client that read nothing for {SEND_TIMEOUT:?}"
                    );
                    return;
                }
            }
        }
        tokio::select! {
            changed = snapshots.changed() => {
                if changed.is_err() {
                    let _ = sink.send(Message::Close(None)).await;
                    return;
                }
                next = Some(snapshots.borrow_and_update().clone());
            }
            message = incoming.next() => match message {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                Some(Ok(_)) => {}
            }
        }
    }
}
