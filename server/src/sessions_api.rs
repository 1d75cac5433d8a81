//! The sessions' REST endpoints: start, stop, annotate, list, read, the
//! metrics (`estimators::metrics`) and export of a recorded session, delete.

use crate::app::{api_error, parse_body as parse, AppState};
use crate::store::sessions::FrameRow;
use crate::store::StoreError;
use axum::extract::{Path, Query, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use estimators::metrics::{self, Series, DEFAULT_MAX_GAP_S};
use protocol::{ApiError, SessionDetail, SessionEvent, SessionInfo, SessionStart};

/// Longest annotation, characters.
const MAX_LABEL_CHARS: usize = 200;

fn store_error(e: StoreError) -> Response {
    let status = match e {
        StoreError::NoSession(_) => StatusCode::NOT_FOUND,
        StoreError::Recording(_) | StoreError::NotRecording(..) | StoreError::StillRecording(_) => {
            StatusCode::CONFLICT
        }
        _ => StatusCode::INTERNAL_SERVER_ERROR,
    };
    let field = matches!(e, StoreError::NoSession(_)).then_some("id");
    api_error(status, e.to_string(), field)
}

fn no_store() -> Response {
    api_error(
        StatusCode::CONFLICT,
        "this server records no sessions (it has no store)",
        None,
    )
}

/// Starts recording a session (one at a time).
#[utoipa::path(post, path = "/api/v1/sessions", tag = "sessions",
    request_body(content = SessionStart, description = "optional name"),
    responses(
        (status = 201, description = "recording", body = SessionInfo),
        (status = 400, description = "malformed body or an unknown field", body = ApiError),
        (status = 409, description = "a session records already, or no store", body = ApiError)))]
pub async fn start(State(state): State<AppState>, body: axum::body::Bytes) -> Response {
    let (Some(store), Some(recorder)) = (&state.store, &state.recorder) else {
        return no_store();
    };
    let start: SessionStart = match parse(&body, "{\"name\"?: text}") {
        Ok(s) => s,
        Err(response) => return response,
    };
    // What the estimator runs with now (the console may have changed the
    // method or the catheter since the server started).
    let mut config = state.session_config.clone();
    if let (Some(settings), Some(fields)) = (&state.estimator, config.as_object_mut()) {
        let now = settings.borrow().clone();
        fields.insert("catheter".into(), serde_json::json!(now.catheter));
        fields.insert("estimator".into(), serde_json::json!(now.method));
        fields.insert("friction_mu".into(), serde_json::json!(now.friction_mu));
    }
    let started = store
        .lock()
        .expect("store lock")
        .start_session(start.name.as_deref(), &config);
    match started {
        Ok(info) => {
            recorder.begin(info.id);
            (StatusCode::CREATED, Json(info)).into_response()
        }
        Err(e) => store_error(e),
    }
}

/// Stops the recording session; everything handed to the writer is
/// committed first.
#[utoipa::path(post, path = "/api/v1/sessions/{id}/stop", tag = "sessions",
    params(("id" = i64, Path, description = "the session")),
    responses(
        (status = 200, description = "stopped", body = SessionInfo),
        (status = 404, description = "no such session", body = ApiError),
        (status = 409, description = "not recording", body = ApiError)))]
pub async fn stop(State(state): State<AppState>, Path(id): Path<i64>) -> Response {
    let (Some(store), Some(recorder)) = (&state.store, &state.recorder) else {
        return no_store();
    };
    if recorder.active().is_some_and(|(active, _)| active == id) {
        tokio::task::block_in_place(|| recorder.end());
    }
    let stopped = store.lock().expect("store lock").stop_session(id);
    match stopped {
        Ok(info) => Json(info).into_response(),
        Err(e) => store_error(e),
    }
}

/// Annotates the recording session at the current time.
#[utoipa::path(post, path = "/api/v1/sessions/{id}/events", tag = "sessions",
    params(("id" = i64, Path, description = "the session")),
    request_body = SessionEvent,
    responses(
        (status = 201, description = "annotated"),
        (status = 400, description = "malformed body or an unknown field", body = ApiError),
        (status = 404, description = "no such session", body = ApiError),
        (status = 409, description = "not recording", body = ApiError),
        (status = 422, description = "an empty or too long label", body = ApiError)))]
pub async fn event(
    State(state): State<AppState>,
    Path(id): Path<i64>,
    body: axum::body::Bytes,
) -> Response {
    let (Some(store), Some(recorder)) = (&state.store, &state.recorder) else {
        return no_store();
    };
    let event: SessionEvent = match parse(&body, "{\"label\": text}") {
        Ok(e) => e,
        Err(response) => return response,
    };
    let chars = event.label.trim().chars().count();
    if chars == 0 || chars > MAX_LABEL_CHARS {
        return api_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("label: {chars} characters, give 1-{MAX_LABEL_CHARS}"),
            Some("label"),
        );
    }
    let t_s = recorder
        .active()
        .filter(|(active, _)| *active == id)
        .map_or(0.0, |(_, t)| t);
    let added = store
        .lock()
        .expect("store lock")
        .add_event(id, t_s, event.label.trim());
    match added {
        Ok(()) => (
            StatusCode::CREATED,
            Json(serde_json::json!({"t_s": t_s, "label": event.label.trim()})),
        )
            .into_response(),
        Err(e) => store_error(e),
    }
}

/// Every recorded session, newest first.
#[utoipa::path(get, path = "/api/v1/sessions", tag = "sessions",
    responses((status = 200, description = "the sessions", body = [SessionInfo])))]
pub async fn list(State(state): State<AppState>) -> Response {
    let Some(store) = &state.store else {
        return Json(Vec::<SessionInfo>::new()).into_response();
    };
    let sessions = store.lock().expect("store lock").sessions();
    match sessions {
        Ok(list) => Json(list).into_response(),
        Err(e) => store_error(e),
    }
}

/// One session with its annotations and what it was recorded with.
#[utoipa::path(get, path = "/api/v1/sessions/{id}", tag = "sessions",
    params(("id" = i64, Path, description = "the session")),
    responses(
        (status = 200, description = "the session", body = SessionDetail),
        (status = 404, description = "no such session", body = ApiError)))]
pub async fn detail(State(state): State<AppState>, Path(id): Path<i64>) -> Response {
    let Some(store) = &state.store else {
        return no_store();
    };
    let found = store.lock().expect("store lock").session(id);
    match found {
        Ok(Some(d)) => Json(d).into_response(),
        Ok(None) => store_error(StoreError::NoSession(id)),
        Err(e) => store_error(e),
    }
}

/// Deletes a session that is not recording.
#[utoipa::path(delete, path = "/api/v1/sessions/{id}", tag = "sessions",
    params(("id" = i64, Path, description = "the session")),
    responses(
        (status = 204, description = "deleted"),
        (status = 404, description = "no such session", body = ApiError),
        (status = 409, description = "recording", body = ApiError)))]
pub async fn delete(State(state): State<AppState>, Path(id): Path<i64>) -> Response {
    let Some(store) = &state.store else {
        return no_store();
    };
    let deleted = store.lock().expect("store lock").delete_session(id);
    match deleted {
        Ok(()) => StatusCode::NO_CONTENT.into_response(),
        Err(e) => store_error(e),
    }
}

/// The session's frames, current (a recording session's writer flushed
/// first).
fn frames(state: &AppState, id: i64) -> Result<Vec<FrameRow>, Response> {
    let Some(store) = &state.store else {
        return Err(no_store());
    };
    if let Some(recorder) = &state.recorder {
        if recorder.active().is_some_and(|(active, _)| active == id) {
            tokio::task::block_in_place(|| recorder.flush());
        }
    }
    let store = store.lock().expect("store lock");
    match store.session_info(id) {
        Ok(Some(_)) => {}
        Ok(None) => return Err(store_error(StoreError::NoSession(id))),
        Err(e) => return Err(store_error(e)),
    }
    store.frames(id).map_err(store_error)
}

/// A series from the frames where `value` has one.
fn series(rows: &[FrameRow], value: impl Fn(&FrameRow) -> Option<f64>) -> Option<Series> {
    let (t, f): (Vec<f64>, Vec<f64>) = rows
        .iter()
        .filter_map(|r| value(r).map(|v| (r.t_s, v)))
        .unzip();
    Series::new(t, f).ok()
}

/// The session's procedure metrics (thesis Sec. 3.3.3, 4.3.4): of the
/// force rendered in the hand and of the frames' own estimates, raw and
/// MA10, against the reference sensor when it recorded one.
#[utoipa::path(get, path = "/api/v1/sessions/{id}/metrics", tag = "sessions",
    params(("id" = i64, Path, description = "the session")),
    responses(
        (status = 200, description = "`rendered`, `frames` and `reference` metrics ({mean, max, fit, peaks, f_min, mae, ma10, alignment}) and `units`"),
        (status = 404, description = "no such session", body = ApiError)))]
pub async fn metrics(State(state): State<AppState>, Path(id): Path<i64>) -> Response {
    let rows = match frames(&state, id) {
        Ok(rows) => rows,
        Err(response) => return response,
    };
    let reference = series(&rows, |r| r.reference_insertion_force_n);
    let rendered = series(&rows, |r| {
        (r.rendered_state != "no_estimate").then_some(r.rendered_insertion_force_n)
    });
    let own = series(&rows, |r| r.frame_insertion_force_n);
    let report = |s: &Option<Series>| {
        s.as_ref()
            .map(|s| metrics::report(s, reference.as_ref(), DEFAULT_MAX_GAP_S))
    };
    Json(serde_json::json!({
        "frames_recorded": rows.len(),
        "rendered": report(&rendered),
        "frames": report(&own),
        "reference": reference.as_ref().map(|r| metrics::metrics(r, None, DEFAULT_MAX_GAP_S)),
        "units": crate::commands::metrics::units(),
    }))
    .into_response()
}

/// `?format=`: `jsonl` (default) or `csv`.
#[derive(serde::Deserialize, utoipa::IntoParams)]
pub struct ExportQuery {
    /// jsonl (one frame per line, everything recorded), csv (the forces) or
    /// mcap (for Foxglove: the catheter, transforms, forces, devices, events).
    format: Option<String>,
}

/// The session as MCAP (`mcap_export`): the catheter, transforms, forces,
/// devices and annotations, for Foxglove.
fn mcap_response(state: &AppState, id: i64, rows: &[FrameRow]) -> Response {
    let Some(store) = &state.store else {
        return no_store();
    };
    let detail = store.lock().expect("store lock").session(id);
    let detail = match detail {
        Ok(Some(d)) => d,
        Ok(None) => return store_error(StoreError::NoSession(id)),
        Err(e) => return store_error(e),
    };
    match crate::mcap_export::to_bytes(&detail, rows) {
        Ok(bytes) => (
            [
                (header::CONTENT_TYPE, "application/x-mcap".to_string()),
                (
                    header::CONTENT_DISPOSITION,
                    format!("attachment; filename=\"session-{id}.mcap\""),
                ),
            ],
            bytes,
        )
            .into_response(),
        Err(e) => api_error(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("cannot write the MCAP export: {e}"),
            None,
        ),
    }
}

/// The session's frames: every recorded field as JSON Lines, the forces
/// as CSV, or everything as MCAP for Foxglove.
#[utoipa::path(get, path = "/api/v1/sessions/{id}/export", tag = "sessions",
    params(("id" = i64, Path, description = "the session"), ExportQuery),
    responses(
        (status = 200, description = "the frames, application/x-ndjson, text/csv or application/x-mcap"),
        (status = 404, description = "no such session", body = ApiError),
        (status = 422, description = "an unknown format", body = ApiError)))]
pub async fn export(
    State(state): State<AppState>,
    Path(id): Path<i64>,
    Query(query): Query<ExportQuery>,
) -> Response {
    let format = query.format.unwrap_or_else(|| "jsonl".into());
    if !matches!(format.as_str(), "jsonl" | "csv" | "mcap") {
        return api_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("format: `{format}`: give jsonl, csv or mcap"),
            Some("format"),
        );
    }
    let rows = match frames(&state, id) {
        Ok(rows) => rows,
        Err(response) => return response,
    };
    if format == "mcap" {
        return mcap_response(&state, id, &rows);
    }
    let mut out = String::new();
    if format == "csv" {
        out.push_str(
            "t_s,frame_t_s,inserted_length_mm,frame_insertion_force_n,rendered_insertion_force_n,\
             rendered_axial_force_n,rendered_uncertainty_n,rendered_state,reference_insertion_force_n\n",
        );
        let o = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
        for r in &rows {
            out.push_str(&format!(
                "{},{},{},{},{},{},{},{},{}\n",
                r.t_s,
                r.frame_t_s,
                o(r.inserted_length_mm),
                o(r.frame_insertion_force_n),
                r.rendered_insertion_force_n,
                r.rendered_axial_force_n,
                r.rendered_uncertainty_n,
                r.rendered_state,
                o(r.reference_insertion_force_n),
            ));
        }
    } else {
        for r in &rows {
            let line = serde_json::json!({
                "t_s": r.t_s,
                "frame_t_s": r.frame_t_s,
                "points_mm": serde_json::from_str::<serde_json::Value>(&r.points_mm).unwrap_or_default(),
                "inserted_length_mm": r.inserted_length_mm,
                "estimate": serde_json::from_str::<serde_json::Value>(&r.estimate).unwrap_or_default(),
                "rendered": {
                    "insertion_force_n": r.rendered_insertion_force_n,
                    "axial_force_n": r.rendered_axial_force_n,
                    "uncertainty_n": r.rendered_uncertainty_n,
                    "state": r.rendered_state,
                },
                "reference_insertion_force_n": r.reference_insertion_force_n,
                "devices": r.devices.as_deref().and_then(|d| serde_json::from_str::<serde_json::Value>(d).ok()),
            });
            out.push_str(&line.to_string());
            out.push('\n');
        }
    }
    let content_type = if format == "csv" {
        "text/csv"
    } else {
        "application/x-ndjson"
    };
    ([(header::CONTENT_TYPE, content_type)], out).into_response()
}
