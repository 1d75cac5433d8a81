//! Keyboard shortcuts for the frequent actions, listed in the header: they
//! work the same controls a click does (so the server sees the same
//! requests). A key typed into a field is the field's.

use leptos::prelude::*;
use wasm_bindgen::JsCast;

/// (key, what it does), in the header's order.
pub const SHORTCUTS: [(&str, &str); 6] = [
    ("a", "acknowledge alarms"),
    ("m", "alarm sound"),
    ("p", "play / pause replay"),
    ("1 2 3", "balance · icord · ifem"),
    ("↑ ↓", "robot: insert · retract a step"),
    ("← → r", "robot: turn a step · resume"),
];

/// Clicks the control with this id, if the page shows it.
fn click(id: &str) {
    if let Some(control) = document()
        .get_element_by_id(id)
        .and_then(|e| e.dyn_into::<web_sys::HtmlElement>().ok())
    {
        control.click();
    }
}

/// Chooses `method` in the estimator panel's select, as a pick would.
fn choose_method(method: &str) {
    let Some(select) = document()
        .get_element_by_id("estimator-method")
        .and_then(|e| e.dyn_into::<web_sys::HtmlSelectElement>().ok())
    else {
        return;
    };
    if select.value() == method {
        return;
    }
    select.set_value(method);
    let init = web_sys::EventInit::new();
    init.set_bubbles(true);
    if let Ok(change) = web_sys::Event::new_with_event_init_dict("change", &init) {
        let _ = select.dispatch_event(&change);
    }
}

/// Listens for the shortcuts on the whole page.
pub fn install() {
    let _ = window_event_listener(leptos::ev::keydown, |event: web_sys::KeyboardEvent| {
        if event.ctrl_key() || event.meta_key() || event.alt_key() || event.repeat() {
            return;
        }
        let typing = event
            .target()
            .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
            .is_some_and(|e| matches!(e.tag_name().as_str(), "INPUT" | "SELECT" | "TEXTAREA"));
        if typing {
            return;
        }
        match event.key().as_str() {
            "a" => click("alarms-ack"),
            "m" => click("alarm-sound"),
            "p" => click("replay-play"),
            "1" => choose_method("balance"),
            "2" => choose_method("icord"),
            "3" => choose_method("ifem"),
            "ArrowUp" => click("robot-insert"),
            "ArrowDown" => click("robot-retract"),
            "ArrowLeft" => click("robot-ccw"),
            "ArrowRight" => click("robot-cw"),
            "r" => click("robot-resume"),
            _ => return,
        }
        event.prevent_default();
    });
}
