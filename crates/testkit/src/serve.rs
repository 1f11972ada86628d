//! `fringecast serve` as a child process for the CLI's server tests: spawn it, read the address
//! it prints on its first stdout line (`fringecast: serving N stream(s) at http://ADDR/…`), and
//! keep draining its stdout so that the pipe never closes under the server.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// The `host:port` of the first `http://` URL in `line`, if there is one.
pub fn address_in(line: &str) -> Option<&str> {
    line.split("http://")
        .nth(1)
        .and_then(|r| r.split('/').next())
        .filter(|a| !a.is_empty())
}

/// Spawn `cmd` (a `fringecast serve …` command with its arguments and stderr already set; its
/// stdout is piped here) and return the child with the address from its first stdout line.
/// The rest of stdout is drained on a thread. Panics, after killing the child, when the first
/// line cannot be read or names no address.
pub fn spawn(cmd: &mut Command) -> (Child, String) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn fringecast serve");
    let Some(stdout) = child.stdout.take() else {
        let _ = child.kill();
        let _ = child.wait();
        panic!("fringecast serve has no stdout pipe");
    };
    let mut out = BufReader::new(stdout);
    let mut line = String::new();
    let read = out.read_line(&mut line);
    let addr = match (&read, address_in(&line)) {
        (Ok(_), Some(a)) => a.to_string(),
        _ => {
            let _ = child.kill();
            let _ = child.wait();
            panic!("no address in the first line of fringecast serve: {line:?} ({read:?})");
        }
    };
    std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
    (child, addr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_address_is_read_from_the_serving_line() {
        assert_eq!(
            address_in(
                "fringecast: serving 1 stream(s) at http://127.0.0.1:40123/?s=x (Ctrl-C to stop)\n"
            ),
            Some("127.0.0.1:40123")
        );
        assert_eq!(
            address_in("fringecast: serving 2 stream(s) at http://[::1]:8080/ (Ctrl-C to stop)"),
            Some("[::1]:8080")
        );
        assert_eq!(address_in("fringecast: error: address in use\n"), None);
        assert_eq!(address_in("at http:///"), None);
        assert_eq!(address_in(""), None);
    }

    #[test]
    fn a_child_that_prints_no_address_is_killed_and_named() {
        let r = std::panic::catch_unwind(|| {
            spawn(Command::new("sh").args(["-c", "echo no address here; sleep 30"]))
        });
        let msg = r.expect_err("no address must panic");
        let text = msg.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(text.contains("no address here"), "{text}");
    }

    #[test]
    fn a_child_that_prints_an_address_is_returned_running() {
        let (mut child, addr) = spawn(Command::new("sh").args([
            "-c",
            "echo 'serving 1 stream(s) at http://127.0.0.1:9/ (Ctrl-C to stop)'; echo more; sleep 30",
        ]));
        assert_eq!(addr, "127.0.0.1:9");
        assert!(child.try_wait().unwrap().is_none(), "still running");
        child.kill().unwrap();
        child.wait().unwrap();
    }
}
