//! X virtual framebuffers (Xvfb) and external programs for the live-rig tests: the projector
//! window is shown on an Xvfb screen and an x11grab "camera" can look at it.
//!
//! [`Xvfb::start`] picks a free display number (from the process id and a per-test salt, so
//! that test binaries running side by side do not collide), starts `Xvfb :N -screen 0 W×H×24`
//! and waits until that server owns the display. The server is stopped on drop (SIGTERM, so
//! that it removes its lock file and socket; SIGKILL if it lingers), also when a test panics.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Whether `cmd` is on the `PATH`.
pub fn have(cmd: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {cmd}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// Whether display `:n` has neither a lock file nor a socket.
pub fn display_free(n: u32) -> bool {
    !Path::new(&format!("/tmp/.X11-unix/X{n}")).exists()
        && !Path::new(&format!("/tmp/.X{n}-lock")).exists()
}

/// A free display number, searched from one derived from the process id and `salt`, such that
/// `n + 7` is free too (room for a display a test keeps unused on purpose).
pub fn free_display(salt: u32) -> u32 {
    let base = 200 + (std::process::id() % 400) * 8 + salt;
    (base..base + 2000)
        .find(|&n| display_free(n) && display_free(n + 7))
        .unwrap_or_else(|| panic!("no free X display number from {base} on"))
}

/// The process id in an X lock file (`/tmp/.XN-lock`).
fn lock_owner(n: u32) -> Option<u32> {
    std::fs::read_to_string(format!("/tmp/.X{n}-lock"))
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// A running Xvfb server (see the module docs).
#[derive(Debug)]
pub struct Xvfb {
    n: u32,
    child: Option<Child>,
}

impl Xvfb {
    /// Start a `width × height` screen on a free display. `None`, with a message, when Xvfb
    /// is not installed (the Debian package `xvfb`, which scripts/install-deps.sh installs).
    pub fn start(width: usize, height: usize, salt: u32) -> Option<Xvfb> {
        if !have("Xvfb") {
            eprintln!(
                "SKIPPED: Xvfb is not installed (Debian package `xvfb`, installed by \
                 scripts/install-deps.sh)"
            );
            return None;
        }
        for _ in 0..20 {
            let n = free_display(salt);
            if let Some(x) = Self::try_on(n, width, height) {
                return Some(x);
            }
            // another server took the number meanwhile: try the next free one
        }
        panic!("Xvfb did not start on any free display");
    }

    /// Start on display `n` (for instance again after [`Xvfb::kill`]); panics if it cannot.
    pub fn start_on(n: u32, width: usize, height: usize) -> Xvfb {
        Self::try_on(n, width, height)
            .unwrap_or_else(|| panic!("Xvfb :{n} did not start (is the display taken?)"))
    }

    fn try_on(n: u32, width: usize, height: usize) -> Option<Xvfb> {
        let child = Command::new("Xvfb")
            .arg(format!(":{n}"))
            .args(["-screen", "0", &format!("{width}x{height}x24")])
            // keep the root window's contents when the last client leaves
            .args(["-nolisten", "tcp", "-noreset"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start Xvfb: {e}"));
        let mut x = Xvfb {
            n,
            child: Some(child),
        };
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(30) {
            let child = x.child.as_mut()?;
            if let Ok(Some(_)) = child.try_wait() {
                x.child = None; // it exited: the display is taken
                return None;
            }
            // the lock file names the server that owns the display: it must be ours
            let ours = lock_owner(n) == Some(child.id());
            if ours && Path::new(&format!("/tmp/.X11-unix/X{n}")).exists() {
                // the socket exists a moment before the server accepts clients
                std::thread::sleep(Duration::from_millis(200));
                return Some(x);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("Xvfb :{n} did not come up within 30 s");
    }

    /// The display number `N`.
    pub fn number(&self) -> u32 {
        self.n
    }

    /// The display name `:N`.
    pub fn display(&self) -> String {
        format!(":{}", self.n)
    }

    /// Stop the server now (SIGTERM, then SIGKILL after 5 s) and wait for it.
    pub fn kill(&mut self) {
        let Some(mut c) = self.child.take() else {
            return;
        };
        let _ = Command::new("kill")
            .args(["-TERM", &c.id().to_string()])
            .status();
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = c.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        self.kill();
    }
}
