//! Harness for the end-to-end tests in `tests/`: start the real `cathsense`
//! binary on a free port, talk to it over real HTTP and websockets, and drive
//! real headless Chromium through the DevTools protocol.
//!
//! The binary is `target/debug/cathsense` (build it first: `scripts/test`
//! does) or the path in `CATHSENSE_BIN`.

pub mod cdp;
pub use server::http_client as http;
pub mod scenes;

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// The repository root (parent of this crate).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("e2e/ lives in the workspace")
        .to_path_buf()
}

/// Where tests leave artifacts (screenshots, server logs).
pub fn artifacts_dir() -> PathBuf {
    let dir = workspace_root().join("e2e").join("artifacts");
    std::fs::create_dir_all(&dir).expect("create e2e/artifacts");
    dir
}

/// The server binary under test.
pub fn cathsense_bin() -> PathBuf {
    let path = std::env::var_os("CATHSENSE_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            workspace_root()
                .join("target")
                .join("debug")
                .join("cathsense")
        });
    assert!(
        path.is_file(),
        "{} not found: build it first (`cargo build -p server`, which scripts/test does) or set CATHSENSE_BIN",
        path.display()
    );
    path
}

/// Runs `cathsense ARGS` to completion from the repository root.
pub fn run_cathsense(args: &[&str]) -> std::process::Output {
    Command::new(cathsense_bin())
        .args(args)
        .current_dir(workspace_root())
        // Never the user's own store.
        .env("CATHSENSE_STORE", artifacts_dir().join("cli.store.sqlite"))
        .output()
        .expect("run cathsense")
}

/// Asserts a subcommand exited successfully, showing its standard error
/// when it did not.
#[track_caller]
pub fn assert_success(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Standard output of a subcommand as JSON Lines, one value per line.
pub fn json_lines(stdout: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not a JSON line ({e}): {l}")))
        .collect()
}

/// A running `cathsense serve`, killed on drop.
pub struct Server {
    child: Child,
    pub addr: SocketAddr,
}

impl Server {
    /// Starts `cathsense serve --addr 127.0.0.1:0 EXTRA...` from the
    /// repository root (static/ and, unless EXTRA names a shape source, the
    /// sample insertion: `--frames data/sample-insertion.frames.jsonl`) and
    /// waits for its "listening" line. Its stderr goes to
    /// `e2e/artifacts/NAME.server.log`.
    pub fn start(name: &str, extra: &[&str]) -> Server {
        let log = std::fs::File::create(artifacts_dir().join(format!("{name}.server.log")))
            .expect("server log");
        // The sample insertion unless the test picks a source (the rig is
        // serve's own default).
        let source: &[&str] = if extra
            .iter()
            .any(|a| ["--frames", "--stereo", "--rig", "--replay"].contains(a))
        {
            &[]
        } else {
            &["--frames", "data/sample-insertion.frames.jsonl"]
        };
        // A store of its own unless the test gives one (never the user's).
        let store = artifacts_dir().join(format!("{name}.store.sqlite"));
        if !extra.contains(&"--store") {
            for suffix in ["", "-wal", "-shm"] {
                let _ = std::fs::remove_file(format!("{}{suffix}", store.display()));
            }
        }
        let store_args: Vec<String> = if extra.contains(&"--store") {
            Vec::new()
        } else {
            vec!["--store".into(), store.display().to_string()]
        };
        let mut child = Command::new(cathsense_bin())
            .args(["serve", "--addr", "127.0.0.1:0"])
            .args(source)
            .args(&store_args)
            .args(extra)
            .current_dir(workspace_root())
            .env("CATHSENSE_LOG", "info")
            // A catheter library of its own (never the user's).
            .env(
                "CATHSENSE_CATHETERS",
                artifacts_dir().join(format!("{name}.catheters")),
            )
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .expect("spawn cathsense serve");
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(url) = line.strip_prefix("cathsense listening on http://") {
                    let _ = tx.send(url.trim().to_string());
                }
            }
        });
        let addr = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(addr) => addr.parse().expect("listening address"),
            Err(_) => {
                let _ = child.kill();
                panic!("cathsense serve did not report its address within 30 s; see e2e/artifacts/{name}.server.log");
            }
        };
        Server { child, addr }
    }

    pub fn http_url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    pub fn ws_url(&self, path: &str) -> String {
        format!("ws://{}{path}", self.addr)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A running `cathsense simulate-device KIND`, killed on drop.
pub struct SimulatedDevice {
    child: Child,
    /// The pseudo-terminal it serves on.
    pub port: String,
}

impl SimulatedDevice {
    /// Starts `cathsense simulate-device KIND EXTRA...` and waits for its
    /// `simulated KIND on PATH` line.
    pub fn start(kind: &str, extra: &[&str]) -> SimulatedDevice {
        let mut child = Command::new(cathsense_bin())
            .args(["simulate-device", kind])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn cathsense simulate-device");
        let stdout = child.stdout.take().expect("piped stdout");
        let prefix = format!("simulated {kind} on ");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Some(path) = line.strip_prefix(&prefix) {
                    let _ = tx.send(path.trim().to_string());
                }
            }
        });
        let port = rx
            .recv_timeout(Duration::from_secs(10))
            .unwrap_or_else(|_| panic!("simulate-device {kind} did not report its port"));
        SimulatedDevice { child, port }
    }

    /// Unplugs it: the process ends and its pseudo-terminal goes away.
    pub fn stop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for SimulatedDevice {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Reads the server's stream (every topic, the forces as increments, as
/// the console reads it) for `wait` and returns the newest value `pick`
/// finds in a snapshot (e.g. the robot state or one force series), each
/// snapshot's force window rebuilt from the increments.
pub async fn newest_in_stream<T>(
    server: &Server,
    wait: Duration,
    pick: impl Fn(protocol::Snapshot) -> Option<T>,
) -> Option<T> {
    use futures_util::StreamExt;
    use tokio_tungstenite::tungstenite::Message;
    let url = server.ws_url(&format!(
        "{}?topics={}",
        protocol::STREAM_PATH,
        protocol::Topics::all().to_query()
    ));
    let (mut socket, _) = tokio_tungstenite::connect_async(url)
        .await
        .expect("websocket");
    let deadline = std::time::Instant::now() + wait;
    let mut last = None;
    let mut window = protocol::ForceWindow::default();
    while let Ok(Some(message)) = tokio::time::timeout_at(deadline.into(), socket.next()).await {
        if let Ok(Message::Text(text)) = message {
            let mut snapshot: protocol::Snapshot =
                serde_json::from_str(&text).expect("snapshot schema");
            window.complete(&mut snapshot);
            last = pick(snapshot).or(last);
        }
    }
    last
}
