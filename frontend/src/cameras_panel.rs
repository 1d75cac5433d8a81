//! Camera previews (`#cameras`): each camera's image as the stereo pipeline
//! saw it, downscaled, with the segmented centerline drawn over it (the
//! `cameras` topic, every two seconds). A source without cameras (a
//! frames file, a replayed session) says so.

use leptos::prelude::*;
use protocol::{CameraPreview, Snapshot};

#[component]
pub fn CamerasPanel(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    // Previews come in some snapshots only: the last ones stay shown.
    let previews = RwSignal::new(Vec::<CameraPreview>::new());
    Effect::new(move |_| {
        snapshot.with(|s| {
            if let Some(s) = s.as_ref().filter(|s| !s.cameras.is_empty()) {
                previews.set(s.cameras.clone());
            }
        })
    });
    view! {
        <div id="cameras" class="cameras" data-previews=move || previews.with(Vec::len)>
            <Show when=move || previews.with(|p| !p.is_empty())
                fallback=|| view! { <p class="muted">"no camera images: the frames come from a file or a recording"</p> }>
                {move || previews.get().into_iter().map(|p| view! {
                    <figure class="camera">
                        <img id=format!("camera-{}", p.camera) width=p.width_px height=p.height_px
                            alt=format!("{} camera", p.camera)
                            src=format!("data:image/jpeg;base64,{}", p.jpeg_base64)/>
                        <figcaption>{format!(
                            "{} · t = {:.1} s · {} px segmented (green)",
                            p.camera, p.t_s, p.segmented_px
                        )}</figcaption>
                    </figure>
                }).collect_view()}
            </Show>
        </div>
    }
}
