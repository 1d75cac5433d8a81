//! Wall-clock time, for what leaves the server stamped (sessions, tokens,
//! Foxglove and OpenIGTLink messages).

/// Seconds since the Unix epoch (0 if the clock is before it).
pub fn now_unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}
