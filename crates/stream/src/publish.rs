//! Publishing a stream's live HLS to somewhere else (docs/hls-publish.md): `--hls-dir DIR`
//! writes the files into a directory (atomically: temp file, fsync, rename; the playlist
//! last), `--hls-push URL` uploads them with HTTP `PUT` and removes old ones with `DELETE`
//! (the convention of FFmpeg's HLS muxer with `-method PUT`). An adaptive ladder is published
//! whole: each rendition into `NAME/`, and the master playlist.
//!
//! Each publisher runs on its own thread and takes segments from the hub's bounded segment
//! channel ([`Hub::subscribe_segments`]): a target that is slow or failing never stalls the
//! pipeline; when the publisher falls [`SEGMENT_QUEUE`](crate::hub::SEGMENT_QUEUE) segments
//! behind, the oldest pending ones are dropped (counted). Failed uploads are retried
//! ([`RETRIES`] times, with a short backoff) and counted in `/metrics`.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::broadcast::error::RecvError;

use crate::hub::{render_playlist, Hub, LiveSegment};
use crate::StreamError;

/// Retries of a failed upload or write before it counts as an error.
pub const RETRIES: u32 = 2;
/// Segments kept past the playlist's window before they are removed (a viewer holding the
/// previous playlist still finds its segments).
pub const GRACE: usize = 2;
/// Timeout of one HTTP connection, request or response.
pub const HTTP_TIMEOUT: Duration = Duration::from_secs(5);

/// Where a publisher writes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Target {
    /// A local directory (created if missing).
    Dir(PathBuf),
    /// An HTTP base URL (`http://host[:port]/path/`); files go to base + name.
    Push(String),
}

impl Target {
    /// Its kind, for `/metrics` (`dir` or `push`).
    pub fn kind(&self) -> &'static str {
        match self {
            Target::Dir(_) => "dir",
            Target::Push(_) => "push",
        }
    }
}

/// Counters of one publisher (`/metrics`: `fringecast_publish_*`).
#[derive(Debug, Default)]
pub struct PublishStats {
    pub kind: &'static str,
    /// Files written or uploaded (segments, playlists, the init message).
    pub files: AtomicU64,
    /// Segments published.
    pub segments: AtomicU64,
    /// Old segments removed.
    pub removed: AtomicU64,
    /// Retried attempts.
    pub retries: AtomicU64,
    /// Operations that failed after every retry.
    pub errors: AtomicU64,
    /// Segments dropped because the publisher fell behind (the oldest pending first).
    pub dropped: AtomicU64,
}

/// One way of putting and removing files.
trait Sink: Send {
    fn put(&mut self, name: &str, content_type: &str, bytes: &[u8]) -> Result<(), String>;
    fn delete(&mut self, name: &str) -> Result<(), String>;
}

/// Files in a directory, each written to a temp file, fsynced and renamed into place.
struct DirSink {
    dir: PathBuf,
}

impl Sink for DirSink {
    fn put(&mut self, name: &str, _: &str, bytes: &[u8]) -> Result<(), String> {
        write_atomically(&self.dir, name, bytes)
            .map_err(|e| format!("writing {}: {e}", self.dir.join(name).display()))
    }
    fn delete(&mut self, name: &str) -> Result<(), String> {
        match std::fs::remove_file(self.dir.join(name)) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(format!("removing {}: {e}", self.dir.join(name).display())),
        }
    }
}

/// Write `dir/name` so that a reader sees either the old file or the whole new one: a temp
/// file (`.name.tmp`) written and fsynced, renamed over `name`, then the directory fsynced.
pub fn write_atomically(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = dir.join(format!(".{name}.tmp"));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, dir.join(name))?;
    std::fs::File::open(dir)?.sync_all()
}

/// HTTP/1.1 `PUT`/`DELETE` to `http://host:port/base/NAME`, one connection per request.
struct PushSink {
    host: String,
    port: u16,
    base: String,
}

/// `http://host[:port][/path]` → host, port, path ending in `/`.
pub fn parse_push_url(url: &str) -> Result<(String, u16, String), StreamError> {
    let bad = || {
        StreamError::Config(format!(
            "--hls-push {url:?}: expected http://HOST[:PORT][/PATH/] (plain HTTP)"
        ))
    };
    let rest = url.strip_prefix("http://").ok_or_else(bad)?;
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    let (host, port) = match authority.rsplit_once(':') {
        Some((h, p)) => (h, p.parse().map_err(|_| bad())?),
        None => (authority, 80),
    };
    if host.is_empty() || path.contains(char::is_whitespace) {
        return Err(bad());
    }
    let mut path = if path.is_empty() {
        "/".to_string()
    } else {
        path.to_string()
    };
    if !path.ends_with('/') {
        path.push('/');
    }
    Ok((host.to_string(), port, path))
}

impl PushSink {
    fn request(&self, method: &str, name: &str, ctype: &str, body: &[u8]) -> Result<(), String> {
        let addr = (self.host.as_str(), self.port)
            .to_socket_addrs()
            .map_err(|e| format!("{}: {e}", self.host))?
            .next()
            .ok_or_else(|| format!("{}: no address", self.host))?;
        let mut s = TcpStream::connect_timeout(&addr, HTTP_TIMEOUT).map_err(|e| e.to_string())?;
        s.set_read_timeout(Some(HTTP_TIMEOUT))
            .map_err(|e| e.to_string())?;
        s.set_write_timeout(Some(HTTP_TIMEOUT))
            .map_err(|e| e.to_string())?;
        let head = format!(
            "{method} {}{name} HTTP/1.1\r\nHost: {}:{}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
            self.base,
            self.host,
            self.port,
            body.len()
        );
        s.write_all(head.as_bytes()).map_err(|e| e.to_string())?;
        s.write_all(body).map_err(|e| e.to_string())?;
        let mut status = [0u8; 12];
        s.read_exact(&mut status)
            .map_err(|e| format!("no response: {e}"))?;
        let code = std::str::from_utf8(&status[9..12])
            .ok()
            .and_then(|c| c.parse::<u16>().ok())
            .unwrap_or(0);
        // the rest of the response is not needed (Connection: close)
        match code {
            200..=299 => Ok(()),
            404 if method == "DELETE" => Ok(()),
            _ => Err(format!("{method} {}{name}: HTTP {code}", self.base)),
        }
    }
}

impl Sink for PushSink {
    fn put(&mut self, name: &str, ctype: &str, bytes: &[u8]) -> Result<(), String> {
        self.request("PUT", name, ctype, bytes)
    }
    fn delete(&mut self, name: &str) -> Result<(), String> {
        self.request("DELETE", name, "text/plain", &[])
    }
}

/// A running publisher: its counters; the thread ends when the stream's hub goes.
#[derive(Debug)]
pub struct Publisher {
    pub stats: Arc<PublishStats>,
    pub target: Target,
}

/// Start publishing `hub`'s HLS to `target`, keeping `window` segments listed. The init
/// message is written first (`init.json`), then every segment, then the playlist. With an
/// adaptive ladder ([`Hub::renditions`]), each other rendition is published into `NAME/`
/// below the target by a thread of its own, and the master playlist (`master.m3u8`, the
/// server's own) is written once every rendition has a playlist there, then after each of the
/// stream's own playlists. The renditions share one set of counters.
pub fn start(hub: &Arc<Hub>, target: Target, window: usize) -> Result<Publisher, StreamError> {
    let stats = Arc::new(PublishStats {
        kind: target.kind(),
        ..Default::default()
    });
    let ready: Arc<Vec<AtomicBool>> = Arc::new(
        hub.renditions
            .iter()
            .map(|_| AtomicBool::new(false))
            .collect(),
    );
    let mut sinks = Vec::with_capacity(1 + hub.renditions.len());
    sinks.push(sink(&target)?);
    for r in &hub.renditions {
        let name = r
            .rendition
            .as_ref()
            .map(|x| x.name.as_str())
            .ok_or_else(|| {
                StreamError::Config(format!(
                    "stream {}: a ladder rendition without a name",
                    hub.id
                ))
            })?;
        sinks.push(sink(&target.child(name))?);
    }
    if let Ok(mut v) = hub.metrics.publishers.lock() {
        v.push(stats.clone());
    }
    let mut sinks = sinks.into_iter();
    if let Some(s) = sinks.next() {
        spawn(
            hub,
            s,
            &stats,
            window,
            Role::Main(ready.clone()),
            target.kind(),
        )?;
    }
    for (i, (r, s)) in hub.renditions.iter().zip(sinks).enumerate() {
        spawn(
            r,
            s,
            &stats,
            window,
            Role::Rendition(ready.clone(), i),
            target.kind(),
        )?;
    }
    Ok(Publisher { stats, target })
}

impl Target {
    /// The target of a ladder rendition's files: `NAME/` below this one.
    fn child(&self, name: &str) -> Target {
        match self {
            Target::Dir(d) => Target::Dir(d.join(name)),
            Target::Push(u) => Target::Push(format!("{}/{name}/", u.trim_end_matches('/'))),
        }
    }
}

fn sink(target: &Target) -> Result<Box<dyn Sink>, StreamError> {
    Ok(match target {
        Target::Dir(d) => {
            std::fs::create_dir_all(d).map_err(|e| {
                StreamError::Config(format!("--hls-dir {}: cannot create it: {e}", d.display()))
            })?;
            Box::new(DirSink { dir: d.clone() })
        }
        Target::Push(url) => {
            let (host, port, base) = parse_push_url(url)?;
            Box::new(PushSink { host, port, base })
        }
    })
}

/// What one publisher thread writes besides its rendition's segments and playlist.
enum Role {
    /// The stream's own rendition: `init.json`, and `master.m3u8` once every other rendition
    /// is `ready` (has published a playlist).
    Main(Arc<Vec<AtomicBool>>),
    /// The ladder's `i`-th other rendition, which sets `ready[i]`.
    Rendition(Arc<Vec<AtomicBool>>, usize),
}

fn spawn(
    hub: &Arc<Hub>,
    mut sink: Box<dyn Sink>,
    stats: &Arc<PublishStats>,
    window: usize,
    role: Role,
    kind: &str,
) -> Result<(), StreamError> {
    let mut rx = hub.subscribe_segments();
    let hub = hub.clone();
    let st = stats.clone();
    let window = window.max(2);
    let name = match (&role, hub.rendition.as_ref()) {
        (Role::Rendition(..), Some(r)) => format!("publish-{kind}-{}", r.name),
        _ => format!("publish-{kind}"),
    };
    std::thread::Builder::new()
        .name(name)
        .spawn(move || {
            let id = hub.id.clone();
            let retry = |what: &str, f: &mut dyn FnMut() -> Result<(), String>| {
                for attempt in 0..=RETRIES {
                    match f() {
                        Ok(()) => return true,
                        Err(e) if attempt == RETRIES => {
                            st.errors.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!("stream {id}: publishing {what} failed: {e}");
                        }
                        Err(_) => {
                            st.retries.fetch_add(1, Ordering::Relaxed);
                            std::thread::sleep(Duration::from_millis(100 << attempt));
                        }
                    }
                }
                false
            };
            let mut init_done = matches!(role, Role::Rendition(..));
            let mut map_done: Option<String> = None;
            let mut listed: VecDeque<LiveSegment> = VecDeque::new();
            let mut on_disk: VecDeque<String> = VecDeque::new();
            loop {
                let seg = match rx.blocking_recv() {
                    Ok(s) => s,
                    Err(RecvError::Lagged(n)) => {
                        st.dropped.fetch_add(n, Ordering::Relaxed);
                        continue;
                    }
                    Err(RecvError::Closed) => return,
                };
                if !init_done {
                    init_done = retry("init.json", &mut || {
                        sink.put("init.json", "application/json", hub.init.as_bytes())
                    });
                    if init_done {
                        st.files.fetch_add(1, Ordering::Relaxed);
                    }
                }
                // fMP4: the init segment before the first segment that follows it (init
                // segments change only when a restarted encoder has new parameter sets; the
                // few old ones are left in place)
                if let Some(m) = seg.map.as_deref() {
                    if map_done.as_deref() != Some(m.uri.as_str()) {
                        if !retry(&m.uri, &mut || sink.put(&m.uri, "video/mp4", &m.bytes)) {
                            continue;
                        }
                        st.files.fetch_add(1, Ordering::Relaxed);
                        map_done = Some(m.uri.clone());
                    }
                }
                let name = seg.uri();
                let kind = if seg.map.is_some() {
                    "video/mp4"
                } else {
                    "video/mp2t"
                };
                if !retry(&name, &mut || sink.put(&name, kind, &seg.bytes)) {
                    continue; // not listed: the playlist names only segments that are there
                }
                st.files.fetch_add(1, Ordering::Relaxed);
                st.segments.fetch_add(1, Ordering::Relaxed);
                on_disk.push_back(name);
                listed.push_back(seg);
                while listed.len() > window {
                    listed.pop_front();
                }
                let text = render_playlist(listed.iter());
                let put_list = |sink: &mut Box<dyn Sink>, name: &str, text: &str| {
                    let ok = retry(name, &mut || {
                        sink.put(name, "application/vnd.apple.mpegurl", text.as_bytes())
                    });
                    if ok {
                        st.files.fetch_add(1, Ordering::Relaxed);
                    }
                    ok
                };
                if put_list(&mut sink, "index.m3u8", &text) {
                    match &role {
                        Role::Rendition(ready, i) => ready[*i].store(true, Ordering::Release),
                        // (None until every rendition has segments in its window)
                        Role::Main(ready)
                            if !ready.is_empty()
                                && ready.iter().all(|r| r.load(Ordering::Acquire)) =>
                        {
                            if let Some(master) = hub.master_playlist() {
                                put_list(&mut sink, "master.m3u8", &master);
                            }
                        }
                        Role::Main(_) => {}
                    }
                }
                while on_disk.len() > window + GRACE {
                    let Some(old) = on_disk.pop_front() else {
                        break;
                    };
                    if retry(&old, &mut || sink.delete(&old)) {
                        st.removed.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        })
        .map_err(|e| StreamError::Config(format!("cannot start the HLS publisher: {e}")))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_urls_are_parsed_or_refused() {
        assert_eq!(
            parse_push_url("http://127.0.0.1:8090/live/a").unwrap(),
            ("127.0.0.1".into(), 8090, "/live/a/".into())
        );
        assert_eq!(
            parse_push_url("http://cdn.example").unwrap(),
            ("cdn.example".into(), 80, "/".into())
        );
        for bad in [
            "https://x/",
            "ftp://x",
            "http://:80/",
            "http://h:port/",
            "x",
        ] {
            assert!(parse_push_url(bad).is_err(), "{bad}");
        }
    }
}
