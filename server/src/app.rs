//! The axum application: console files, REST API, snapshot websocket.

use crate::pipeline::{DeviceRegistry, Published};
use crate::sessions_api;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path as AxumPath, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::any;
use axum::{Json, Router};
use futures_util::{SinkExt, StreamExt};
use protocol::{
    ApiError, CatheterEntry, CatheterInfo, DeviceState, DeviceStatus, EstimatorSettings,
    EstimatorUpdate, HapticsSettings, HapticsUpdate, Health, RobotInfo, RobotTarget, Snapshot,
    Topics, OPENAPI_PATH,
};
use std::path::Path;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tower_http::services::ServeDir;
use tower_http::set_header::SetResponseHeaderLayer;
use utoipa::OpenApi as _;
use utoipa_axum::{router::OpenApiRouter, routes};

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
    /// The store the API's tokens are checked against and sessions are
    /// kept in; None: no tokens (loopback clients only), no sessions.
    pub store: Option<Arc<Mutex<crate::store::Store>>>,
    /// The session recording's writer (with a store).
    pub recorder: Option<crate::recorder::Recorder>,
    /// What a session is recorded with (catheter, estimator, source), JSON.
    pub session_config: serde_json::Value,
    /// The live estimator's settings; the pipeline applies what is sent.
    pub estimator: Option<Arc<watch::Sender<EstimatorSettings>>>,
    /// How the haptic renderers render; they apply what is sent.
    pub haptics: Option<Arc<watch::Sender<HapticsSettings>>>,
    /// The robot targets' rate limit ([`TARGETS_PER_S`]).
    pub target_budget: Arc<Mutex<TokenBucket>>,
    /// The replay the frames come from, when they are not live.
    pub replay: Option<crate::pipeline::Replay>,
    /// The vessel model the estimator was given, for the console's 3D view.
    pub vessels: Option<Arc<protocol::VesselModel>>,
}

impl AppState {
    /// The catheter the estimators assume now (chosen through `PUT
    /// /api/v1/estimator`, else the one the server started with).
    pub fn catheter_now(&self) -> CatheterInfo {
        self.estimator
            .as_ref()
            .map_or_else(|| self.catheter.clone(), |s| s.borrow().catheter.clone())
    }
}

/// Robot targets accepted per second, sustained (a burst of as many).
pub const TARGETS_PER_S: f64 = 20.0;

/// A token bucket: `rate` per second, at most `rate` held.
#[derive(Debug)]
pub struct TokenBucket {
    tokens: f64,
    rate: f64,
    at: Instant,
}

impl TokenBucket {
    pub fn new(rate: f64) -> TokenBucket {
        TokenBucket {
            tokens: rate,
            rate,
            at: Instant::now(),
        }
    }

    /// Takes a token if one is there.
    pub fn take(&mut self, now: Instant) -> bool {
        let elapsed = now.saturating_duration_since(self.at).as_secs_f64();
        self.tokens = (self.tokens + elapsed * self.rate).min(self.rate);
        self.at = now;
        let taken = self.tokens >= 1.0;
        if taken {
            self.tokens -= 1.0;
        }
        taken
    }
}

/// The REST API's OpenAPI document: every route below, from the handlers'
/// annotations (`GET /api/v1/openapi.json` serves it).
#[derive(utoipa::OpenApi)]
#[openapi(modifiers(&BearerAuth), security(("bearer" = [])), info(
    title = "CathSense",
    description = "Image-based catheter force estimation and haptic feedback: \
                   health, devices, catheters, the patient robot and the live \
                   websocket stream. Every error is JSON {\"error\", \"field\"?}: \
                   400 malformed, 404 unknown, 409 not in this state, 422 out of range."
))]
struct ApiDoc;

/// The document's security scheme: `Authorization: Bearer TOKEN` (tokens
/// from `cathsense token add`; none needed from loopback while none exist).
struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        openapi
            .components
            .get_or_insert_with(Default::default)
            .add_security_scheme(
                "bearer",
                SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
            );
    }
}

/// The API routes and their OpenAPI document.
fn api() -> (Router<AppState>, utoipa::openapi::OpenApi) {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(health))
        .routes(routes!(stream))
        .routes(routes!(foxglove))
        .routes(routes!(robot_info))
        .routes(routes!(robot_target))
        .routes(routes!(robot_resume))
        .routes(routes!(devices))
        .routes(routes!(device))
        .routes(routes!(catheters, catheter_add))
        .routes(routes!(catheter))
        .routes(routes!(openapi_json))
        .routes(routes!(estimator_get, estimator_put))
        .routes(routes!(vessels))
        .routes(routes!(haptics_get, haptics_put))
        .routes(routes!(sessions_api::start, sessions_api::list))
        .routes(routes!(sessions_api::detail, sessions_api::delete))
        .routes(routes!(sessions_api::stop))
        .routes(routes!(sessions_api::event))
        .routes(routes!(sessions_api::metrics))
        .routes(routes!(sessions_api::export))
        .routes(routes!(replay_get, replay_put))
        .routes(routes!(login))
        .routes(routes!(logout))
        .split_for_parts()
}

/// The OpenAPI document, built once.
pub fn openapi() -> &'static utoipa::openapi::OpenApi {
    static DOCUMENT: OnceLock<utoipa::openapi::OpenApi> = OnceLock::new();
    DOCUMENT.get_or_init(|| {
        let mut document = api().1;
        document.info.version = env!("CARGO_PKG_VERSION").to_string();
        document
    })
}

pub fn router(state: AppState, static_dir: &Path) -> Router {
    let console = ServeDir::new(static_dir);
    api()
        .0
        .route("/api/{*rest}", any(api_not_found))
        .route_layer(axum::middleware::from_fn_with_state(
            state.clone(),
            authorize,
        ))
        .fallback_service(console)
        // The console bundle is rebuilt in place; never serve a stale one.
        .layer(SetResponseHeaderLayer::overriding(
            header::CACHE_CONTROL,
            HeaderValue::from_static("no-cache"),
        ))
        .with_state(state)
}

/// The token cookie the console's login sets (the websocket may carry it).
pub const TOKEN_COOKIE: &str = "cathsense_token";

/// Who may call the API. With tokens in the store: every request carries
/// one (`Authorization: Bearer`, else a `token` query parameter or the
/// [`TOKEN_COOKIE`]), 401 without or with an unknown one; an observer may
/// only read (403 otherwise). Without tokens only loopback clients are
/// served (403). Every change of state is logged with the token's name.
async fn authorize(
    State(state): State<AppState>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    // The login checks the token it is given; a logout only clears a cookie.
    if [protocol::LOGIN_PATH, protocol::LOGOUT_PATH].contains(&request.uri().path()) {
        return next.run(request).await;
    }
    let reads = matches!(
        *request.method(),
        axum::http::Method::GET | axum::http::Method::HEAD
    );
    let loopback = request
        .extensions()
        .get::<axum::extract::ConnectInfo<std::net::SocketAddr>>()
        .is_none_or(|peer| peer.0.ip().is_loopback());
    let checked = state.store.as_ref().map(|store| {
        let store = store.lock().expect("store lock");
        match store.has_tokens() {
            Ok(false) => Ok(None),
            Ok(true) => match presented_token(&request) {
                None => Err(api_error(
                    StatusCode::UNAUTHORIZED,
                    "this server needs a token: `Authorization: Bearer TOKEN` (the websocket: \
                     `?token=TOKEN`); an operator creates one with `cathsense token add`",
                    None,
                )),
                Some(token) => match store.authenticate(&token) {
                    Ok(Some(who)) => Ok(Some(who)),
                    Ok(None) => Err(api_error(
                        StatusCode::UNAUTHORIZED,
                        "unknown or revoked token",
                        None,
                    )),
                    Err(e) => Err(api_error(
                        StatusCode::INTERNAL_SERVER_ERROR,
                        e.to_string(),
                        None,
                    )),
                },
            },
            Err(e) => Err(api_error(
                StatusCode::INTERNAL_SERVER_ERROR,
                e.to_string(),
                None,
            )),
        }
    });
    let who = match checked {
        Some(Err(response)) => return response,
        Some(Ok(who)) => who,
        None => None,
    };
    match &who {
        None if !loopback => {
            return api_error(
                StatusCode::FORBIDDEN,
                "no API tokens exist: only loopback clients are served; create one with \
                 `cathsense token add --role operator --name NAME`",
                None,
            )
        }
        Some((name, crate::store::Role::Observer)) if !reads => {
            return api_error(
                StatusCode::FORBIDDEN,
                format!("`{name}` is an observer: it may read, not change"),
                None,
            )
        }
        _ => {}
    }
    if !reads {
        let by = who
            .as_ref()
            .map_or("a loopback client (no tokens)", |(n, _)| n.as_str());
        tracing::info!("{} {} by {by}", request.method(), request.uri().path());
    }
    next.run(request).await
}

/// The replay's state: what it replays, where, how fast.
#[utoipa::path(get, path = "/api/v1/replay", tag = "replay",
    responses(
        (status = 200, description = "the replay", body = protocol::ReplayState),
        (status = 409, description = "the frames are live, not a replay", body = ApiError)))]
async fn replay_get(State(state): State<AppState>) -> Response {
    match &state.replay {
        Some(replay) => Json(replay.state()).into_response(),
        None => not_replaying(),
    }
}

fn not_replaying() -> Response {
    api_error(
        StatusCode::CONFLICT,
        "the frames are live, not a replay (`serve --replay SESSION` or `--frames FILE`)",
        None,
    )
}

/// Changes how the replay plays: its speed, a seek, play or pause.
#[utoipa::path(put, path = "/api/v1/replay", tag = "replay",
    request_body = protocol::ReplayUpdate,
    responses(
        (status = 200, description = "the replay now", body = protocol::ReplayState),
        (status = 400, description = "malformed body or an unknown field", body = ApiError),
        (status = 409, description = "the frames are live, not a replay", body = ApiError),
        (status = 422, description = "a speed outside [0.1, 10] or a position outside the replay", body = ApiError)))]
async fn replay_put(State(state): State<AppState>, body: axum::body::Bytes) -> Response {
    let Some(replay) = &state.replay else {
        return not_replaying();
    };
    let update: protocol::ReplayUpdate =
        match parse_body(&body, "{\"speed\"?, \"position_s\"?, \"playing\"?}") {
            Ok(u) => u,
            Err(response) => return response,
        };
    let (lo, hi) = devices::replay::SPEED_RANGE;
    if let Some(speed) = update.speed {
        if !(speed.is_finite() && (lo..=hi).contains(&speed)) {
            return api_error(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("speed: {speed} is outside [{lo}, {hi}] recorded s per s"),
                Some("speed"),
            );
        }
    }
    let duration = replay.controls.duration_s;
    if let Some(at) = update.position_s {
        if !(at.is_finite() && (0.0..=duration).contains(&at)) {
            return api_error(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("position_s: {at} s is outside the replay's [0, {duration:.3}] s"),
                Some("position_s"),
            );
        }
    }
    if let Some(speed) = update.speed {
        replay.controls.set_speed(speed);
    }
    if let Some(at) = update.position_s {
        replay.controls.seek(at);
    }
    if let Some(playing) = update.playing {
        replay.controls.set_playing(playing);
    }
    Json(replay.state()).into_response()
}

/// The console's login: checks the token and sets it as an HttpOnly,
/// same-site cookie, which the console's requests and websocket then carry.
#[utoipa::path(post, path = "/api/v1/login", tag = "access",
    request_body = protocol::Login,
    responses(
        (status = 200, description = "logged in: the token's name and role; sets the cookie", body = protocol::Identity),
        (status = 400, description = "malformed body or an unknown field", body = ApiError),
        (status = 401, description = "unknown or revoked token", body = ApiError),
        (status = 409, description = "this server has no tokens (loopback clients need none)", body = ApiError)))]
async fn login(State(state): State<AppState>, body: axum::body::Bytes) -> Response {
    let login: protocol::Login = match parse_body(&body, "{\"token\"}") {
        Ok(login) => login,
        Err(response) => return response,
    };
    let Some(store) = &state.store else {
        return api_error(StatusCode::CONFLICT, "this server keeps no tokens", None);
    };
    let found = {
        let store = store.lock().expect("store lock");
        match store.has_tokens() {
            Ok(true) => store
                .authenticate(login.token.trim())
                .map(|who| (true, who)),
            other => other.map(|has| (has, None)),
        }
    };
    match found {
        Ok((false, _)) => api_error(
            StatusCode::CONFLICT,
            "no API tokens exist: loopback clients need none; create one with `cathsense token \
             add --role operator --name NAME`",
            None,
        ),
        Ok((true, None)) => api_error(
            StatusCode::UNAUTHORIZED,
            "unknown or revoked token",
            Some("token"),
        ),
        Ok((true, Some((name, role)))) => {
            tracing::info!("console login by {name} ({})", role.as_str());
            let cookie = format!(
                "{TOKEN_COOKIE}={}; Path=/; HttpOnly; SameSite=Strict",
                login.token.trim()
            );
            (
                [(header::SET_COOKIE, cookie)],
                Json(protocol::Identity {
                    name,
                    role: role.as_str().to_string(),
                }),
            )
                .into_response()
        }
        Err(e) => api_error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string(), None),
    }
}

/// The console's logout: clears the token cookie.
#[utoipa::path(post, path = "/api/v1/logout", tag = "access",
    responses((status = 204, description = "the cookie is cleared")))]
async fn logout() -> Response {
    (
        StatusCode::NO_CONTENT,
        [(
            header::SET_COOKIE,
            format!("{TOKEN_COOKIE}=; Path=/; HttpOnly; SameSite=Strict; Max-Age=0"),
        )],
    )
        .into_response()
}

/// The token a request carries: `Authorization: Bearer`, else the `token`
/// query parameter, else the console's cookie.
fn presented_token(request: &axum::extract::Request) -> Option<String> {
    let headers = request.headers();
    if let Some(bearer) = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
    {
        return Some(bearer.trim().to_string());
    }
    if let Some(query) = request.uri().query() {
        if let Some(token) = query
            .split('&')
            .find_map(|pair| pair.strip_prefix("token="))
        {
            return Some(token.to_string());
        }
    }
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|c| {
            c.trim()
                .strip_prefix(&format!("{TOKEN_COOKIE}="))
                .map(str::to_string)
        })
}

/// The server's version, uptime, devices, catheter and live estimate.
#[utoipa::path(get, path = "/api/v1/health", tag = "status",
    responses((status = 200, description = "the server's state", body = Health)))]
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
        catheter: state.catheter_now(),
        estimate: state.estimates.borrow().as_ref().map(|e| e.to_wire()),
    })
}

/// This document (OpenAPI 3.1).
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "status",
    responses((status = 200, description = "the OpenAPI document of every REST endpoint")))]
async fn openapi_json() -> Json<&'static utoipa::openapi::OpenApi> {
    Json(openapi())
}

/// A JSON error `{"error", "field"?}` with `status`.
pub(crate) fn api_error(
    status: StatusCode,
    error: impl Into<String>,
    field: Option<&str>,
) -> Response {
    (
        status,
        Json(ApiError {
            error: error.into(),
            field: field.map(str::to_string),
        }),
    )
        .into_response()
}

/// A JSON body of type T, or 400 naming the field serde names.
pub(crate) fn parse_body<T: serde::de::DeserializeOwned>(
    body: &[u8],
    shape: &str,
) -> Result<T, Response> {
    let body = if body.iter().all(u8::is_ascii_whitespace) {
        b"{}".as_slice()
    } else {
        body
    };
    serde_json::from_slice(body).map_err(|e| {
        let text = e.to_string();
        api_error(
            StatusCode::BAD_REQUEST,
            format!("body must be {shape}: {text}"),
            named_field(&text),
        )
    })
}

/// The field a serde message names (``unknown field `x` ``, ``missing field
/// `x` ``), if it names one.
fn named_field(message: &str) -> Option<&str> {
    message.split('`').nth(1)
}

fn no_robot() -> Response {
    api_error(
        StatusCode::CONFLICT,
        "no robot: serve on the simulated rig, or with --robot PORT",
        None,
    )
}

/// Every device plugin's state.
#[utoipa::path(get, path = "/api/v1/devices", tag = "devices",
    responses((status = 200, description = "every device plugin, connected or not", body = [DeviceState])))]
async fn devices(State(state): State<AppState>) -> Json<Vec<DeviceState>> {
    Json(state.devices.states(Instant::now()))
}

/// One device plugin's state.
#[utoipa::path(get, path = "/api/v1/devices/{id}", tag = "devices",
    params(("id" = String, Path, description = "the plugin's id, as `/api/v1/devices` lists it")),
    responses(
        (status = 200, description = "the device", body = DeviceState),
        (status = 404, description = "no such device", body = ApiError)))]
async fn device(State(state): State<AppState>, AxumPath(id): AxumPath<String>) -> Response {
    let all = state.devices.states(Instant::now());
    match all.iter().find(|d| d.id == id) {
        Some(d) => Json(d.clone()).into_response(),
        None => api_error(
            StatusCode::NOT_FOUND,
            format!(
                "no device `{id}`; devices: {}",
                all.iter()
                    .map(|d| d.id.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Some("id"),
        ),
    }
}

/// The catheter library: the built-in catheters and those saved with
/// `cathsense catheter identify --save`.
#[utoipa::path(get, path = "/api/v1/catheters", tag = "catheters",
    responses((status = 200, description = "every catheter the server can load by id", body = [CatheterEntry])))]
async fn catheters(State(state): State<AppState>) -> Json<Vec<CatheterEntry>> {
    let entries = crate::inputs::catheter_ids()
        .into_iter()
        .filter_map(|id| crate::inputs::library_catheter(&id).ok())
        .map(|c| catheter_entry(&state, &c))
        .collect();
    Json(entries)
}

/// Adds a catheter to the library: `id` and the catheter file's fields
/// (docs/formats.md: length, outer_diameter, inner_diameter,
/// youngs_modulus, poisson, density, stiffness_rel_uncertainty?), each
/// checked.
#[utoipa::path(post, path = "/api/v1/catheters", tag = "catheters",
    request_body(content = Object, description = "{\"id\", \"length\" mm, \"outer_diameter\" mm, \"inner_diameter\" mm, \"youngs_modulus\" MPa, \"poisson\", \"density\" kg/mm^3, \"stiffness_rel_uncertainty\"?}"),
    responses(
        (status = 201, description = "added", body = CatheterEntry),
        (status = 400, description = "malformed body, a missing or unknown field", body = ApiError),
        (status = 409, description = "the id exists", body = ApiError),
        (status = 422, description = "a value out of range, or an id that is not a library id", body = ApiError)))]
async fn catheter_add(State(state): State<AppState>, body: axum::body::Bytes) -> Response {
    let mut object: serde_json::Map<String, serde_json::Value> =
        match parse_body(&body, "a catheter: {\"id\", \"length\", ...}") {
            Ok(o) => o,
            Err(response) => return response,
        };
    let Some(id) = object
        .remove("id")
        .and_then(|v| v.as_str().map(str::to_string))
    else {
        return api_error(StatusCode::BAD_REQUEST, "id: missing (a text)", Some("id"));
    };
    if !crate::inputs::is_library_id(&id) {
        return api_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("id: `{id}` is not a library id (letters, digits, -, _, .)"),
            Some("id"),
        );
    }
    if crate::inputs::catheter_ids().contains(&id) {
        return api_error(
            StatusCode::CONFLICT,
            format!("id: `{id}` exists"),
            Some("id"),
        );
    }
    let text = serde_json::Value::Object(object).to_string();
    let catheter = match estimators::catheter::Catheter::from_json(&id, &text) {
        Ok(c) => c,
        Err(estimators::catheter::CatheterError::Field { field, problem }) => {
            return api_error(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("{field}: {problem}"),
                Some(field),
            )
        }
        Err(e) => {
            let text = e.to_string();
            return api_error(StatusCode::BAD_REQUEST, &text, named_field(&text));
        }
    };
    let Some(dir) = crate::inputs::catheter_library_dir() else {
        return api_error(
            StatusCode::CONFLICT,
            "no catheter library: set CATHSENSE_CATHETERS (or HOME)",
            None,
        );
    };
    match crate::inputs::save_to_library(&dir, &id, &catheter) {
        Ok(path) => {
            tracing::info!("catheter `{id}` added to {}", path.display());
            (StatusCode::CREATED, Json(catheter_entry(&state, &catheter))).into_response()
        }
        Err(e) => api_error(StatusCode::INTERNAL_SERVER_ERROR, e, None),
    }
}

/// One catheter of the library.
#[utoipa::path(get, path = "/api/v1/catheters/{id}", tag = "catheters",
    params(("id" = String, Path, description = "a library id, as `/api/v1/catheters` lists it")),
    responses(
        (status = 200, description = "the catheter", body = CatheterEntry),
        (status = 404, description = "no such catheter", body = ApiError),
        (status = 422, description = "the library's file for it is not a valid catheter", body = ApiError)))]
async fn catheter(State(state): State<AppState>, AxumPath(id): AxumPath<String>) -> Response {
    if !crate::inputs::catheter_ids().contains(&id) {
        return api_error(
            StatusCode::NOT_FOUND,
            format!(
                "no catheter `{id}`; catheters: {}",
                crate::inputs::catheter_ids().join(", ")
            ),
            Some("id"),
        );
    }
    match crate::inputs::library_catheter(&id) {
        Ok(c) => Json(catheter_entry(&state, &c)).into_response(),
        Err(e) => api_error(StatusCode::UNPROCESSABLE_ENTITY, e, Some("id")),
    }
}

fn catheter_entry(state: &AppState, catheter: &estimators::catheter::Catheter) -> CatheterEntry {
    let info = crate::inputs::catheter_info(catheter);
    CatheterEntry {
        in_use: info.id == state.catheter_now().id,
        info,
    }
}

fn no_estimator() -> Response {
    api_error(
        StatusCode::CONFLICT,
        "this server runs no live estimator",
        None,
    )
}

/// The live estimator: method, friction, vessel model, port prior.
#[utoipa::path(get, path = "/api/v1/estimator", tag = "estimator",
    responses(
        (status = 200, description = "the settings", body = EstimatorSettings),
        (status = 409, description = "no live estimator", body = ApiError)))]
async fn estimator_get(State(state): State<AppState>) -> Response {
    match &state.estimator {
        Some(settings) => Json(settings.borrow().clone()).into_response(),
        None => no_estimator(),
    }
}

/// Changes the live estimator from the next frame on (the safe output
/// holds through the step until three frames agree).
#[utoipa::path(put, path = "/api/v1/estimator", tag = "estimator",
    request_body = EstimatorUpdate,
    responses(
        (status = 200, description = "the settings now", body = EstimatorSettings),
        (status = 400, description = "malformed body or an unknown field", body = ApiError),
        (status = 409, description = "the vessel model asked for is not loaded", body = ApiError),
        (status = 422, description = "an unknown method or catheter, a friction outside [0, 1], or a comparison with the live method itself", body = ApiError)))]
async fn estimator_put(State(state): State<AppState>, body: axum::body::Bytes) -> Response {
    let Some(settings) = &state.estimator else {
        return no_estimator();
    };
    let update: EstimatorUpdate = match parse_body(
        &body,
        "{\"method\"?, \"friction_mu\"?, \"vessels\"?, \"catheter\"?, \"compare\"?}",
    ) {
        Ok(u) => u,
        Err(response) => return response,
    };
    let mut next = settings.borrow().clone();
    if let Some(method) = update.method {
        if crate::pipeline::LiveEstimator::parse(&method).is_none() {
            return api_error(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("method: `{method}`: give balance, icord or ifem"),
                Some("method"),
            );
        }
        next.method = method;
    }
    if let Some(mu) = update.friction_mu {
        if !(mu.is_finite() && (0.0..=1.0).contains(&mu)) {
            return api_error(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("friction_mu: {mu} is outside [0, 1]"),
                Some("friction_mu"),
            );
        }
        next.friction_mu = mu;
    }
    if let Some(vessels) = update.vessels {
        if vessels && next.vessel_model.is_none() {
            return api_error(
                StatusCode::CONFLICT,
                "vessels: no vessel model is loaded (serve --vessels FILE)",
                Some("vessels"),
            );
        }
        next.vessels = vessels;
    }
    if let Some(id) = update.catheter {
        let ids = crate::inputs::catheter_ids();
        if !ids.contains(&id) {
            return api_error(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!(
                    "catheter: no `{id}` in the library; catheters: {}",
                    ids.join(", ")
                ),
                Some("catheter"),
            );
        }
        match crate::inputs::library_catheter(&id) {
            Ok(catheter) => next.catheter = crate::inputs::catheter_info(&catheter),
            Err(e) => {
                return api_error(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    format!("catheter: {e}"),
                    Some("catheter"),
                )
            }
        }
    }
    let asked_to_compare = update.compare.is_some();
    if let Some(compare) = update.compare {
        next.compare = match compare.as_str() {
            "none" => None,
            method if crate::pipeline::LiveEstimator::parse(method).is_none() => {
                return api_error(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    format!("compare: `{method}`: give balance, icord, ifem or none"),
                    Some("compare"),
                )
            }
            method => Some(method.to_string()),
        };
    }
    // A switch to the compared method ends the comparison; asking to
    // compare the live method with itself is refused.
    if next.compare.as_deref() == Some(next.method.as_str()) && !asked_to_compare {
        next.compare = None;
    }
    if next.compare.as_deref() == Some(next.method.as_str()) {
        return api_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("compare: {} is the live method already", next.method),
            Some("compare"),
        );
    }
    settings.send_replace(next.clone());
    Json(next).into_response()
}

/// The vessel model the live estimator was given (the registered phantom
/// on the rig, or `serve --vessels FILE`): tubes with their radii, mm.
#[utoipa::path(get, path = "/api/v1/vessels", tag = "estimator",
    responses(
        (status = 200, description = "the vessel model", body = protocol::VesselModel),
        (status = 404, description = "no vessel model is loaded", body = ApiError)))]
async fn vessels(State(state): State<AppState>) -> Response {
    match &state.vessels {
        Some(model) => Json(model.as_ref()).into_response(),
        None => api_error(
            StatusCode::NOT_FOUND,
            "no vessel model is loaded (serve --vessels FILE, or the rig)",
            None,
        ),
    }
}

/// The haptic devices running and how they render.
fn haptics_now(state: &AppState, settings: &watch::Sender<HapticsSettings>) -> HapticsSettings {
    HapticsSettings {
        devices: state
            .devices
            .states(Instant::now())
            .into_iter()
            .filter(|d| d.kind == protocol::DeviceKind::HapticBrake)
            .map(|d| d.id)
            .collect(),
        ..settings.borrow().clone()
    }
}

/// How the haptic devices render the force: on or off, gain, limit.
#[utoipa::path(get, path = "/api/v1/haptics", tag = "haptics",
    responses(
        (status = 200, description = "the settings and the devices", body = HapticsSettings),
        (status = 409, description = "no haptic rendering", body = ApiError)))]
async fn haptics_get(State(state): State<AppState>) -> Response {
    match &state.haptics {
        Some(settings) => Json(haptics_now(&state, settings)).into_response(),
        None => api_error(StatusCode::CONFLICT, "this server renders no haptics", None),
    }
}

/// Changes the haptic rendering at once (every device's next set-point).
#[utoipa::path(put, path = "/api/v1/haptics", tag = "haptics",
    request_body = HapticsUpdate,
    responses(
        (status = 200, description = "the settings now", body = HapticsSettings),
        (status = 400, description = "malformed body or an unknown field", body = ApiError),
        (status = 422, description = "a gain outside [0, 2] or a limit outside (0, 10] N", body = ApiError)))]
async fn haptics_put(State(state): State<AppState>, body: axum::body::Bytes) -> Response {
    let Some(settings) = &state.haptics else {
        return api_error(StatusCode::CONFLICT, "this server renders no haptics", None);
    };
    let update: HapticsUpdate =
        match parse_body(&body, "{\"enabled\"?, \"gain\"?, \"force_limit_n\"?}") {
            Ok(u) => u,
            Err(response) => return response,
        };
    let mut next = settings.borrow().clone();
    if let Some(gain) = update.gain {
        if !(gain.is_finite() && (0.0..=2.0).contains(&gain)) {
            return api_error(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("gain: {gain} is outside [0, 2]"),
                Some("gain"),
            );
        }
        next.gain = gain;
    }
    if let Some(limit) = update.force_limit_n {
        if !(limit.is_finite() && limit > 0.0 && limit <= 10.0) {
            return api_error(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("force_limit_n: {limit} N is outside (0, 10] N"),
                Some("force_limit_n"),
            );
        }
        next.force_limit_n = limit;
    }
    if let Some(enabled) = update.enabled {
        next.enabled = enabled;
    }
    settings.send_replace(next);
    Json(haptics_now(&state, settings)).into_response()
}

/// The patient robot: its limits, encoders, target and interlock.
#[utoipa::path(get, path = "/api/v1/robot", tag = "robot",
    responses(
        (status = 200, description = "the robot", body = RobotInfo),
        (status = 409, description = "no robot in this configuration", body = ApiError)))]
async fn robot_info(State(state): State<AppState>) -> Response {
    let Some(rig) = &state.robot else {
        return no_robot();
    };
    Json(RobotInfo {
        interactive: rig.interactive,
        min_insertion_mm: MIN_TARGET_INSERTION_MM,
        max_insertion_mm: rig.max_insertion_mm,
        max_rotation_deg: devices::robot::controls::MAX_ROTATION_DEG,
        state: crate::pipeline::robot_snapshot(rig),
    })
    .into_response()
}

/// The shortest insertion a target may ask for, mm: the catheter stays
/// through the introducer.
const MIN_TARGET_INSERTION_MM: f64 = 10.0;

/// Moves the robot to a target (within its velocity limits), through the
/// interlock; on the rig in interactive mode only.
#[utoipa::path(post, path = "/api/v1/robot/target", tag = "robot",
    request_body = RobotTarget,
    responses(
        (status = 200, description = "the target accepted", body = RobotTarget),
        (status = 400, description = "not a target: malformed JSON, a missing, unknown or non-numeric field", body = ApiError),
        (status = 409, description = "no robot, or a scripted rig", body = ApiError),
        (status = 422, description = "a field out of range", body = ApiError),
        (status = 429, description = "more than 20 targets per second", body = ApiError)))]
async fn robot_target(State(state): State<AppState>, body: axum::body::Bytes) -> Response {
    let Some(rig) = &state.robot else {
        return no_robot();
    };
    if !rig.interactive {
        return api_error(
            StatusCode::CONFLICT,
            "the rig runs a scripted scenario; start `cathsense serve --rig interactive` to drive it",
            None,
        );
    }
    if !state
        .target_budget
        .lock()
        .expect("budget lock")
        .take(Instant::now())
    {
        return api_error(
            StatusCode::TOO_MANY_REQUESTS,
            format!("more than {TARGETS_PER_S} robot targets per second: slow down"),
            None,
        );
    }
    let target = match parse_target(&body) {
        Ok(t) => t,
        Err((error, field)) => return api_error(StatusCode::BAD_REQUEST, error, field.as_deref()),
    };
    if !(MIN_TARGET_INSERTION_MM..=rig.max_insertion_mm).contains(&target.insertion_mm) {
        return api_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!(
                "insertion_mm: {} mm is outside [{MIN_TARGET_INSERTION_MM}, {}] mm",
                target.insertion_mm, rig.max_insertion_mm
            ),
            Some("insertion_mm"),
        );
    }
    let max_rotation_deg = devices::robot::controls::MAX_ROTATION_DEG;
    if target.rotation_deg.abs() > max_rotation_deg {
        return api_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!(
                "rotation_deg: {} deg is outside [-{max_rotation_deg}, {max_rotation_deg}] deg",
                target.rotation_deg
            ),
            Some("rotation_deg"),
        );
    }
    rig.target.set(devices::robot::controls::RobotCommand {
        insertion_mm: target.insertion_mm,
        rotation_deg: target.rotation_deg,
    });
    Json(target).into_response()
}

/// A [`RobotTarget`] from a request body, or why not and the field: an
/// object with exactly `insertion_mm` and `rotation_deg`, finite numbers.
fn parse_target(body: &[u8]) -> Result<RobotTarget, (String, Option<String>)> {
    const SHAPE: &str = "body must be {\"insertion_mm\": mm, \"rotation_deg\": deg}";
    let value: serde_json::Value =
        serde_json::from_slice(body).map_err(|e| (format!("{SHAPE}: {e}"), None))?;
    let Some(object) = value.as_object() else {
        return Err((format!("{SHAPE}: not a JSON object"), None));
    };
    if let Some(unknown) = object
        .keys()
        .find(|k| !matches!(k.as_str(), "insertion_mm" | "rotation_deg"))
    {
        return Err((
            format!("{unknown}: unknown field; {SHAPE}"),
            Some(unknown.clone()),
        ));
    }
    let number = |name: &str| match object.get(name) {
        None => Err((format!("{name}: missing; {SHAPE}"), Some(name.to_string()))),
        Some(v) => v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
            (
                format!("{name}: {v} is not a finite number"),
                Some(name.to_string()),
            )
        }),
    };
    Ok(RobotTarget {
        insertion_mm: number("insertion_mm")?,
        rotation_deg: number("rotation_deg")?,
    })
}

/// Releases the insertion interlock (the operator's explicit action);
/// refused while its cause persists.
#[utoipa::path(post, path = "/api/v1/robot/resume", tag = "robot",
    responses(
        (status = 200, description = "insertion released"),
        (status = 409, description = "no robot, or the cause of the hold persists", body = ApiError)))]
async fn robot_resume(State(state): State<AppState>) -> Response {
    let Some(rig) = &state.robot else {
        return no_robot();
    };
    let result = rig.safety.lock().expect("safety lock").resume();
    match result {
        Ok(()) => Json(serde_json::json!({"held": null})).into_response(),
        Err(cause) => api_error(
            StatusCode::CONFLICT,
            format!("insertion stays held: {cause}"),
            None,
        ),
    }
}

async fn api_not_found(uri: axum::http::Uri) -> Response {
    api_error(
        StatusCode::NOT_FOUND,
        format!("no such endpoint: {} (see {OPENAPI_PATH})", uri.path()),
        None,
    )
}

/// `?topics=` of the live stream.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct StreamQuery {
    /// Comma-separated topics: shape, forces, devices, alarms, session.
    /// Without it: shape, forces, devices and alarms, each message whole
    /// (its whole force window); with it, the force window comes once and
    /// then as increments (`forces_increment`).
    topics: Option<String>,
}

/// The live stream: a websocket of JSON snapshots (shape, forces, devices,
/// robot, the rendered estimate), the newest each time one is published;
/// `?topics=` chooses what they carry, and then the forces come whole
/// first, as increments after (a client that names no topics gets every
/// message whole, so the simplest client keeps working).
#[utoipa::path(get, path = "/api/v1/stream", tag = "status", params(StreamQuery),
    responses((status = 101, description = "websocket upgrade; each text message a Snapshot", body = Snapshot),
              (status = 400, description = "an unknown topic", body = ApiError)))]
async fn stream(
    ws: WebSocketUpgrade,
    State(state): State<AppState>,
    axum::extract::Query(query): axum::extract::Query<StreamQuery>,
) -> Response {
    let topics = match Topics::parse(query.topics.as_deref().unwrap_or("")) {
        Ok(topics) => topics,
        Err(e) => return api_error(StatusCode::BAD_REQUEST, e, Some("topics")),
    };
    let increments = query.topics.is_some();
    let snapshots = state.snapshots.clone();
    ws.on_upgrade(move |socket| send_snapshots(socket, snapshots, topics, increments))
}

/// The live stream in the Foxglove WebSocket protocol (subprotocol
/// `foxglove.websocket.v1` or `foxglove.sdk.v1`; `server::foxglove`): open
/// it in Foxglove as a "Foxglove WebSocket" connection.
#[utoipa::path(get, path = "/api/v1/foxglove", tag = "status",
    responses((status = 101, description = "websocket upgrade: serverInfo, advertise of the MCAP export's channels, then binary message data for each subscription")))]
async fn foxglove(ws: WebSocketUpgrade, State(state): State<AppState>) -> Response {
    let snapshots = state.snapshots.clone();
    let diameter_m = state.catheter_now().outer_diameter_mm * 1e-3;
    ws.protocols(crate::foxglove::SUBPROTOCOLS)
        .on_upgrade(move |socket| crate::foxglove::serve_client(socket, snapshots, diameter_m))
}

/// Sends the current snapshot, then the newest one each time it changes.
/// While a send is pending the client simply misses the snapshots published
/// meanwhile: the watch channel holds only the latest. With `increments`
/// the forces go as increments while the client has every `seq`, whole
/// after a gap.
async fn send_snapshots(
    socket: WebSocket,
    mut snapshots: watch::Receiver<Arc<Published>>,
    topics: Topics,
    increments: bool,
) {
    let (mut sink, mut incoming) = socket.split();
    let mut next = Some(snapshots.borrow_and_update().clone());
    let mut last_sent: Option<u64> = None;
    loop {
        if let Some(published) = next.take() {
            let increment = increments && last_sent.is_some_and(|seq| seq + 1 == published.seq);
            let text = published.encoded(topics, increment);
            match tokio::time::timeout(SEND_TIMEOUT, sink.send(Message::Text(text))).await {
                Ok(Ok(())) => last_sent = Some(published.seq),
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

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;
    use axum::http::Request;
    use tower::ServiceExt;

    fn state(robot: Option<devices::robot::controls::RobotControls>) -> AppState {
        let (_snapshots_tx, snapshots) =
            watch::channel(Arc::new(Published::new(0, None, Vec::new())));
        let (_estimates_tx, estimates) = watch::channel(None);
        AppState {
            started: Instant::now(),
            devices: DeviceRegistry::new(Vec::new()),
            catheter: crate::inputs::catheter_info(
                &estimators::catheter::Catheter::builtin(estimators::catheter::RUNWAY_6FR).unwrap(),
            ),
            snapshots,
            estimates,
            robot,
            store: None,
            recorder: None,
            session_config: serde_json::Value::Null,
            estimator: None,
            haptics: None,
            target_budget: Arc::new(Mutex::new(TokenBucket::new(TARGETS_PER_S))),
            replay: None,
            vessels: None,
        }
    }

    fn interactive_robot() -> devices::robot::controls::RobotControls {
        devices::robot::controls::RobotControls::new(
            2.0,
            true,
            devices::robot::controls::RobotCommand {
                insertion_mm: 40.0,
                rotation_deg: 0.0,
            },
            600.0,
        )
    }

    async fn call(
        state: AppState,
        method: &str,
        path: &str,
        body: &str,
    ) -> (StatusCode, serde_json::Value) {
        let dir = tempfile::tempdir().unwrap();
        let response = router(state, dir.path())
            .oneshot(
                Request::builder()
                    .method(method)
                    .uri(path)
                    .body(Body::from(body.to_string()))
                    .unwrap(),
            )
            .await
            .unwrap();
        let status = response.status();
        let bytes = axum::body::to_bytes(response.into_body(), 1 << 20)
            .await
            .unwrap();
        (
            status,
            serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null),
        )
    }

    /// Every route is in the OpenAPI document, and every path the document
    /// lists is served by its handler (not the API's catch-all 404).
    #[tokio::test]
    async fn the_openapi_document_covers_every_route() {
        let document = openapi();
        let paths: Vec<&String> = document.paths.paths.keys().collect();
        for route in [
            protocol::HEALTH_PATH,
            protocol::STREAM_PATH,
            protocol::ROBOT_PATH,
            protocol::ROBOT_TARGET_PATH,
            protocol::ROBOT_RESUME_PATH,
            protocol::DEVICES_PATH,
            "/api/v1/devices/{id}",
            protocol::CATHETERS_PATH,
            "/api/v1/catheters/{id}",
            protocol::OPENAPI_PATH,
            protocol::ESTIMATOR_PATH,
            protocol::HAPTICS_PATH,
            protocol::VESSELS_PATH,
            protocol::SESSIONS_PATH,
            "/api/v1/sessions/{id}",
            "/api/v1/sessions/{id}/stop",
            "/api/v1/sessions/{id}/events",
            "/api/v1/sessions/{id}/metrics",
            "/api/v1/sessions/{id}/export",
        ] {
            assert!(
                paths.iter().any(|p| *p == route),
                "{route} not in {paths:?}"
            );
        }
        for (path, item) in &document.paths.paths {
            let id = if path.starts_with(protocol::SESSIONS_PATH) {
                "1"
            } else {
                "runway-6fr"
            };
            let concrete = path.replace("{id}", id);
            for (method, present) in [("GET", item.get.is_some()), ("POST", item.post.is_some())] {
                if !present {
                    continue;
                }
                let (_, body) =
                    call(state(Some(interactive_robot())), method, &concrete, "{}").await;
                let error = body["error"].as_str().unwrap_or("");
                assert!(
                    !error.starts_with("no such endpoint"),
                    "{method} {path}: {body}"
                );
            }
        }
        let (status, body) = call(state(None), "GET", "/api/v1/nothing", "").await;
        assert_eq!(status, StatusCode::NOT_FOUND);
        assert!(
            body["error"].as_str().unwrap().contains("openapi.json"),
            "{body}"
        );
        let (status, body) = call(state(None), "GET", protocol::OPENAPI_PATH, "").await;
        assert_eq!(status, StatusCode::OK);
        assert!(
            body["openapi"].as_str().unwrap().starts_with("3.1"),
            "{}",
            body["openapi"]
        );
    }

    /// The vessel model is served as the estimator was given it; without
    /// one the answer is 404 saying how to load one.
    #[tokio::test]
    async fn the_vessel_model_is_served_when_one_is_loaded() {
        let (status, body) = call(state(None), "GET", protocol::VESSELS_PATH, "").await;
        assert_eq!(status, StatusCode::NOT_FOUND);
        assert!(
            body["error"].as_str().unwrap().contains("--vessels"),
            "{body}"
        );
        let model = protocol::VesselModel {
            source: "phantom.json".into(),
            name: "tube".into(),
            vessels: vec![protocol::VesselTube {
                name: "aorta".into(),
                points_mm: vec![[0.0, 0.0, 0.0, 10.0], [0.0, 0.0, 100.0, 9.0]],
            }],
        };
        let with = AppState {
            vessels: Some(Arc::new(model.clone())),
            ..state(None)
        };
        let (status, body) = call(with, "GET", protocol::VESSELS_PATH, "").await;
        assert_eq!(status, StatusCode::OK);
        let served: protocol::VesselModel = serde_json::from_value(body).unwrap();
        assert_eq!(served, model);
    }

    /// Out of range is 422 naming the field; malformed, unknown or missing
    /// fields are 400 naming it where there is one; a good target is taken.
    #[tokio::test]
    async fn robot_targets_are_bounded_and_errors_name_their_field() {
        for (body, status, field) in [
            (
                r#"{"insertion_mm": 50, "rotation_deg": 1e308}"#,
                StatusCode::UNPROCESSABLE_ENTITY,
                Some("rotation_deg"),
            ),
            (
                r#"{"insertion_mm": 5000, "rotation_deg": 0}"#,
                StatusCode::UNPROCESSABLE_ENTITY,
                Some("insertion_mm"),
            ),
            (
                r#"{"insertion_mm": 50, "rotation_deg": 0, "speed": 9}"#,
                StatusCode::BAD_REQUEST,
                Some("speed"),
            ),
            (
                r#"{"insertion_mm": 50}"#,
                StatusCode::BAD_REQUEST,
                Some("rotation_deg"),
            ),
            (
                r#"{"insertion_mm": "far", "rotation_deg": 0}"#,
                StatusCode::BAD_REQUEST,
                Some("insertion_mm"),
            ),
            (
                r#"{"insertion_mm": 50, "rotation_deg": 1e400}"#,
                StatusCode::BAD_REQUEST,
                None,
            ),
            ("[50, 0]", StatusCode::BAD_REQUEST, None),
        ] {
            let (got, json) = call(
                state(Some(interactive_robot())),
                "POST",
                protocol::ROBOT_TARGET_PATH,
                body,
            )
            .await;
            assert_eq!(got, status, "{body}: {json}");
            assert_eq!(json["field"].as_str(), field, "{body}: {json}");
            assert!(json["error"].is_string(), "{body}: {json}");
        }
        let (got, json) = call(
            state(Some(interactive_robot())),
            "POST",
            protocol::ROBOT_TARGET_PATH,
            r#"{"insertion_mm": 80, "rotation_deg": -30}"#,
        )
        .await;
        assert_eq!(got, StatusCode::OK, "{json}");
        assert_eq!(json["insertion_mm"], 80.0);
        let (got, _) = call(state(None), "POST", protocol::ROBOT_TARGET_PATH, "{}").await;
        assert_eq!(got, StatusCode::CONFLICT);
    }

    async fn call_as(
        state: AppState,
        method: &str,
        path: &str,
        body: &str,
        token: Option<&str>,
        peer: Option<&str>,
    ) -> StatusCode {
        let dir = tempfile::tempdir().unwrap();
        let mut request = Request::builder().method(method).uri(path);
        if let Some(token) = token {
            request = request.header(header::AUTHORIZATION, format!("Bearer {token}"));
        }
        let mut request = request.body(Body::from(body.to_string())).unwrap();
        if let Some(peer) = peer {
            request
                .extensions_mut()
                .insert(axum::extract::ConnectInfo::<std::net::SocketAddr>(
                    peer.parse().unwrap(),
                ));
        }
        router(state, dir.path())
            .oneshot(request)
            .await
            .unwrap()
            .status()
    }

    /// Without tokens only loopback clients are served; once one exists a
    /// request needs one (401), an observer reads and changes nothing
    /// (403), an operator moves the robot; the websocket takes `?token=`.
    #[tokio::test]
    async fn tokens_and_roles_gate_the_api() {
        let dir = tempfile::tempdir().unwrap();
        let store = crate::store::Store::open(&dir.path().join("s.sqlite")).unwrap();
        let store = Arc::new(Mutex::new(store));
        let gated = |method: &'static str,
                     path: String,
                     token: Option<String>,
                     peer: Option<&'static str>| {
            let state = AppState {
                store: Some(store.clone()),
                ..state(Some(interactive_robot()))
            };
            async move {
                let body = r#"{"insertion_mm": 60, "rotation_deg": 0}"#;
                call_as(state, method, &path, body, token.as_deref(), peer).await
            }
        };
        let health = || protocol::HEALTH_PATH.to_string();
        let target = || protocol::ROBOT_TARGET_PATH.to_string();
        let (local, remote) = (Some("127.0.0.1:5000"), Some("10.1.2.3:5000"));
        assert_eq!(gated("GET", health(), None, local).await, StatusCode::OK);
        assert_eq!(
            gated("GET", health(), None, remote).await,
            StatusCode::FORBIDDEN
        );
        let (operator, observer) = {
            let s = store.lock().unwrap();
            (
                s.add_token("robot-script", crate::store::Role::Operator)
                    .unwrap(),
                s.add_token("viewer", crate::store::Role::Observer).unwrap(),
            )
        };
        let (op, ob) = (Some(operator), Some(observer.clone()));
        let stream = format!("{}?token={observer}", protocol::STREAM_PATH);
        for (method, path, token, peer, expected) in [
            ("GET", health(), None, None, StatusCode::UNAUTHORIZED),
            (
                "GET",
                health(),
                Some("cst_nope".to_string()),
                None,
                StatusCode::UNAUTHORIZED,
            ),
            ("GET", health(), ob.clone(), remote, StatusCode::OK),
            ("POST", target(), ob.clone(), None, StatusCode::FORBIDDEN),
            (
                "POST",
                protocol::ROBOT_RESUME_PATH.to_string(),
                ob.clone(),
                None,
                StatusCode::FORBIDDEN,
            ),
            ("POST", target(), op.clone(), None, StatusCode::OK),
            (
                "GET",
                protocol::STREAM_PATH.to_string(),
                None,
                None,
                StatusCode::UNAUTHORIZED,
            ),
        ] {
            let got = gated(method, path.clone(), token, peer).await;
            assert_eq!(got, expected, "{method} {path}");
        }
        // The stream without upgrade headers: past the gate it is refused
        // by the websocket extractor, before it with 401.
        let through = gated("GET", stream, None, None).await;
        assert!(
            through != StatusCode::UNAUTHORIZED && through != StatusCode::FORBIDDEN,
            "{through}"
        );
        store.lock().unwrap().revoke("robot-script").unwrap();
        assert_eq!(
            gated("POST", target(), op, None).await,
            StatusCode::UNAUTHORIZED
        );
    }

    /// Haptics settings change within their ranges and refuse the rest
    /// naming the field; the renderers' channel carries the change.
    #[tokio::test]
    async fn haptics_settings_are_validated_and_reach_the_renderers() {
        let sender = Arc::new(watch::channel(crate::actuation::default_haptics()).0);
        let mut rendered = sender.subscribe();
        let with = || AppState {
            haptics: Some(sender.clone()),
            ..state(None)
        };
        for (body, status, field) in [
            (
                r#"{"gain": 3}"#,
                StatusCode::UNPROCESSABLE_ENTITY,
                Some("gain"),
            ),
            (
                r#"{"force_limit_n": 0}"#,
                StatusCode::UNPROCESSABLE_ENTITY,
                Some("force_limit_n"),
            ),
            (
                r#"{"force_limit_n": 1e308}"#,
                StatusCode::UNPROCESSABLE_ENTITY,
                Some("force_limit_n"),
            ),
            (
                r#"{"enable": false}"#,
                StatusCode::BAD_REQUEST,
                Some("enable"),
            ),
            ("[", StatusCode::BAD_REQUEST, None),
        ] {
            let (got, json) = call(with(), "PUT", protocol::HAPTICS_PATH, body).await;
            assert_eq!(got, status, "{body}: {json}");
            assert_eq!(json["field"].as_str(), field, "{body}: {json}");
        }
        assert!(
            !rendered.has_changed().unwrap(),
            "a refused change reaches nothing"
        );
        let (got, json) = call(
            with(),
            "PUT",
            protocol::HAPTICS_PATH,
            r#"{"gain": 0.5, "enabled": false}"#,
        )
        .await;
        assert_eq!(got, StatusCode::OK, "{json}");
        assert!(rendered.has_changed().unwrap());
        let now = rendered.borrow_and_update().clone();
        assert_eq!((now.gain, now.enabled), (0.5, false));
        let (got, json) = call(with(), "GET", protocol::HAPTICS_PATH, "").await;
        assert_eq!((got, json["gain"].as_f64()), (StatusCode::OK, Some(0.5)));
    }

    /// Targets beyond 20 a second are refused with 429; the budget refills.
    #[test]
    fn robot_targets_are_rate_limited() {
        let mut bucket = TokenBucket::new(TARGETS_PER_S);
        let start = Instant::now();
        let taken = (0..30).filter(|_| bucket.take(start)).count();
        assert_eq!(taken, 20);
        assert!(!bucket.take(start));
        assert!(
            bucket.take(start + Duration::from_millis(60)),
            "one back after 50 ms"
        );
        assert!(!bucket.take(start + Duration::from_millis(60)));
    }

    /// The library lists the built-in catheter, marks the one in use and
    /// answers an unknown id (or a path) with 404 naming `id`.
    #[tokio::test]
    async fn catheters_and_devices_are_listed_and_unknown_ids_are_404() {
        let (status, list) = call(state(None), "GET", protocol::CATHETERS_PATH, "").await;
        assert_eq!(status, StatusCode::OK);
        let runway = list
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["id"] == "runway-6fr")
            .expect("the built-in catheter");
        assert_eq!(runway["in_use"], true);
        assert!(runway["bending_stiffness_nmm2"].as_f64().unwrap() > 0.0);
        for path in [
            "/api/v1/catheters/nope",
            "/api/v1/catheters/..%2Fetc%2Fpasswd",
            "/api/v1/devices/nope",
        ] {
            let (status, body) = call(state(None), "GET", path, "").await;
            assert_eq!(status, StatusCode::NOT_FOUND, "{path}: {body}");
            assert_eq!(body["field"], "id", "{path}: {body}");
        }
        let (status, body) = call(state(None), "GET", protocol::DEVICES_PATH, "").await;
        assert_eq!((status, body), (StatusCode::OK, serde_json::json!([])));
        let (status, body) = call(
            state(Some(interactive_robot())),
            "GET",
            protocol::ROBOT_PATH,
            "",
        )
        .await;
        assert_eq!(status, StatusCode::OK, "{body}");
        assert_eq!(body["max_insertion_mm"], 600.0);
    }

    proptest::proptest! {
        /// Any body is refused with a JSON error naming what it can, or
        /// taken; a taken target is finite and within the robot's range.
        #[test]
        fn no_robot_target_body_panics_or_escapes_its_bounds(
            text in "\\PC{0,120}",
            insertion in proptest::num::f64::ANY,
            rotation in proptest::num::f64::ANY,
        ) {
            let runtime = tokio::runtime::Builder::new_current_thread().build().unwrap();
            let numbers = format!(r#"{{"insertion_mm": {insertion:e}, "rotation_deg": {rotation:e}}}"#);
            for body in [text.as_str(), numbers.as_str()] {
                let (status, json) = runtime.block_on(call(
                    state(Some(interactive_robot())),
                    "POST",
                    protocol::ROBOT_TARGET_PATH,
                    body,
                ));
                if status == StatusCode::OK {
                    let i = json["insertion_mm"].as_f64().unwrap();
                    let r = json["rotation_deg"].as_f64().unwrap();
                    proptest::prop_assert!((MIN_TARGET_INSERTION_MM..=600.0).contains(&i), "{}", json);
                    proptest::prop_assert!(r.abs() <= devices::robot::controls::MAX_ROTATION_DEG, "{}", json);
                } else {
                    proptest::prop_assert!(
                        matches!(status, StatusCode::BAD_REQUEST | StatusCode::UNPROCESSABLE_ENTITY),
                        "{}: {} {}", body, status, json
                    );
                    proptest::prop_assert!(json["error"].is_string(), "{}", json);
                }
            }
        }
    }
}
