//! Wall-clock time, for what leaves the server stamped (sessions, tokens,
//! Foxglove and OpenIGTLink messages).

/// Seconds since the Unix epoch (0 if the clock is before it).
pub fn now_unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The calling thread's CPU time so far: what a computation costs one
/// core, without the time a shared host lends the core elsewhere (its
/// steal) or other threads take it, which wall time counts.
pub fn thread_cpu() -> std::time::Duration {
    #[cfg(unix)]
    {
        let mut t = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes the timespec it is given.
        if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) } == 0 {
            return std::time::Duration::new(t.tv_sec as u64, t.tv_nsec as u32);
        }
    }
    process_start().elapsed()
}

/// Milliseconds of the calling thread's CPU time since `since`
/// ([`thread_cpu`]).
pub fn thread_cpu_ms_since(since: std::time::Duration) -> f64 {
    thread_cpu().saturating_sub(since).as_secs_f64() * 1e3
}

/// Where a platform without a thread CPU clock measures wall time from.
fn process_start() -> std::time::Instant {
    static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    *START.get_or_init(std::time::Instant::now)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The thread's CPU time advances by about the work done on it, and
    /// not while it sleeps.
    #[test]
    fn thread_cpu_time_counts_work_not_sleep() {
        let start = thread_cpu();
        std::thread::sleep(std::time::Duration::from_millis(200));
        let slept_ms = thread_cpu_ms_since(start);
        assert!(slept_ms < 50.0, "{slept_ms} ms of CPU while asleep");
        let start = thread_cpu();
        let wall = std::time::Instant::now();
        let mut x = 0u64;
        while wall.elapsed() < std::time::Duration::from_millis(100) {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        let worked_ms = thread_cpu_ms_since(start);
        assert!(
            worked_ms > 0.0 && worked_ms <= wall.elapsed().as_secs_f64() * 1e3 + 5.0,
            "{worked_ms}"
        );
    }
}
