//! Number formatting with units, shared by the panels.

/// A force in N with a precision that suits the 0-2 N range of catheter forces.
pub fn newtons(value_n: f64) -> String {
    format!("{value_n:.3} N")
}

/// "Nice" tick step (1, 2 or 5 times a power of ten) for about `target` ticks
/// over `span`.
pub fn tick_step(span: f64, target: f64) -> f64 {
    let raw = (span / target).max(1e-12);
    let power = 10f64.powf(raw.log10().floor());
    let fraction = raw / power;
    let nice = if fraction < 1.5 {
        1.0
    } else if fraction < 3.5 {
        2.0
    } else if fraction < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * power
}
