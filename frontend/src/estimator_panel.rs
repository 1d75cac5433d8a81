//! The live estimator (`#estimator`): the method reading the frames, the
//! catheter it assumes, its friction and vessel model (`GET
//! /api/v1/estimator`); choosing another method or catheter (from the
//! library, `GET /api/v1/catheters`) PUTs it, and the pipeline switches on
//! its next frame (the safe output holding through the step). The server's
//! answer is what is shown.

use leptos::prelude::*;
use protocol::{CatheterEntry, EstimatorSettings, EstimatorUpdate, CATHETERS_PATH};

/// The methods the live pipeline runs, with what each is.
const METHODS: [(&str, &str); 3] = [
    ("balance", "balance · moment balance"),
    ("icord", "icord · Cosserat rod"),
    ("ifem", "ifem · beam FEM"),
];

/// Sends `body` (None: reads) and shows the settings the server answers
/// with, or its error.
fn exchange(
    body: Option<String>,
    settings: RwSignal<Option<EstimatorSettings>>,
    error: RwSignal<Option<String>>,
) {
    leptos::task::spawn_local(async move {
        let method = if body.is_some() { "PUT" } else { "GET" };
        let answer = crate::connection::fetch_json(method, "/api/v1/estimator", body.as_deref())
            .await
            .and_then(|v| serde_json::from_value(v).map_err(|e| e.to_string()));
        match answer {
            Ok(now) => {
                settings.set(Some(now));
                error.set(None);
            }
            Err(e) => error.set(Some(e)),
        }
    });
}

/// One line of what the estimator runs with.
fn describe(s: &EstimatorSettings) -> String {
    let friction = if s.friction_mu > 0.0 {
        format!("kinetic friction μ {:.2}", s.friction_mu)
    } else {
        "frictionless contacts".to_string()
    };
    let vessels = match (&s.vessel_model, s.vessels) {
        (None, _) => "no vessel model".to_string(),
        (Some(model), true) => format!("vessel model {model}"),
        (Some(_), false) => "vessel model off".to_string(),
    };
    format!("{friction} · {vessels}")
}

#[component]
pub fn EstimatorPanel() -> impl IntoView {
    let settings = RwSignal::new(None::<EstimatorSettings>);
    let error = RwSignal::new(None::<String>);
    exchange(None, settings, error);
    let put = move |update: EstimatorUpdate| {
        exchange(serde_json::to_string(&update).ok(), settings, error);
    };
    let choose = move |event| {
        put(EstimatorUpdate {
            method: Some(event_target_value(&event)),
            ..EstimatorUpdate::default()
        })
    };
    let current = move || settings.with(|s| s.as_ref().map(|s| s.method.clone()));
    // The library, read once (a catheter added later shows after a reload).
    let library = RwSignal::new(Vec::<String>::new());
    leptos::task::spawn_local(async move {
        let listed = crate::connection::fetch_json("GET", CATHETERS_PATH, None).await;
        if let Some(entries) = listed
            .ok()
            .and_then(|v| serde_json::from_value::<Vec<CatheterEntry>>(v).ok())
        {
            library.set(entries.into_iter().map(|e| e.info.id).collect());
        }
    });
    let choose_catheter = move |event| {
        put(EstimatorUpdate {
            catheter: Some(event_target_value(&event)),
            ..EstimatorUpdate::default()
        })
    };
    let catheter = move || settings.with(|s| s.as_ref().map(|s| s.catheter.id.clone()));
    let compare = move || {
        settings.with(|s| {
            s.as_ref()
                .and_then(|s| s.compare.clone())
                .unwrap_or_else(|| "none".into())
        })
    };
    let choose_compare = move |event| {
        put(EstimatorUpdate {
            compare: Some(event_target_value(&event)),
            ..EstimatorUpdate::default()
        })
    };
    view! {
        <Show when=move || settings.with(Option::is_some) fallback=move || view! {
            <p class="muted" id="estimator-state">{move || error.get().unwrap_or_else(|| "reading the estimator…".into())}</p>
        }>
            <div class="estimator" id="estimator">
                <label for="estimator-method">"method "</label>
                <select id="estimator-method" on:change=choose prop:value=move || current().unwrap_or_default()>
                    {METHODS.iter().map(|(id, label)| view! {
                        <option value=*id selected=move || current().as_deref() == Some(*id)>{*label}</option>
                    }).collect_view()}
                </select>
                <label for="estimator-catheter">" catheter "</label>
                <select id="estimator-catheter" on:change=choose_catheter prop:value=move || catheter().unwrap_or_default()>
                    {move || {
                        let mut ids = library.get();
                        if let Some(id) = catheter().filter(|id| !ids.contains(id)) {
                            // Started from a file, not the library.
                            ids.insert(0, id);
                        }
                        ids.into_iter().map(|id| {
                            let shown = id.clone();
                            view! { <option value=id.clone() selected=move || catheter().as_deref() == Some(id.as_str())>{shown}</option> }
                        }).collect_view()
                    }}
                </select>
                <label for="estimator-compare">" compare "</label>
                <select id="estimator-compare" on:change=choose_compare prop:value=compare>
                    <option value="none" selected=move || compare() == "none">"none"</option>
                    {METHODS.iter().map(|(id, _)| view! {
                        <option value=*id selected=move || compare() == *id
                            disabled=move || current().as_deref() == Some(*id)>{*id}</option>
                    }).collect_view()}
                </select>
                <p class="muted" id="estimator-state">{move || settings.with(|s| s.as_ref().map(describe).unwrap_or_default())}</p>
                <p class="error" id="estimator-error" class:absent=move || error.with(Option::is_none)>{move || error.get().unwrap_or_default()}</p>
            </div>
        </Show>
    }
}
