//! A nats-server of one's own on a loopback port, JetStream in a temporary
//! folder: what the demo's live step runs against (the tests start theirs
//! the same way).

use anyhow::{Context, Result};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The server binary: `$MVASSOC_NATS_SERVER`, else `nats-server` on the PATH.
pub fn find_server() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("MVASSOC_NATS_SERVER") {
        return Some(PathBuf::from(p));
    }
    std::env::split_paths(&std::env::var_os("PATH")?).map(|d| d.join("nats-server")).find(|p| p.is_file())
}

/// A running server, stopped when dropped.
pub struct LocalServer {
    child: Child,
    port: u16,
    _dir: tempfile::TempDir,
}

impl LocalServer {
    /// Starts `bin` on a free loopback port and waits until it listens.
    pub fn start(bin: &std::path::Path) -> Result<Self> {
        let dir = tempfile::tempdir().context("a folder for the server's JetStream store")?;
        let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
        let child = Command::new(bin)
            .args(["-a", "127.0.0.1", "-p", &port.to_string(), "-js", "-sd"])
            .arg(dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| format!("{}: cannot start nats-server", bin.display()))?;
        let mut s = Self { child, port, _dir: dir };
        let t = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            if t.elapsed() > Duration::from_secs(20) || s.child.try_wait()?.is_some() {
                anyhow::bail!("{}: nats-server did not listen on 127.0.0.1:{port}", bin.display());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(s)
    }

    /// `nats://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }
}

impl Drop for LocalServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
