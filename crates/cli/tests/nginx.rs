//! fringecast as an HLS origin: its HTTP semantics (cache headers, validators, ranges, HEAD,
//! CORS, program date-time, the init message over HTTP), and behind Debian's nginx configured
//! from `deploy/nginx/` (free loopback ports, a temporary prefix): 20 HLS clients at the live
//! edge while the origin sees about one request per segment and about one playlist request per
//! `max-age`; a WebSocket upgrade through nginx; a published `--hls-dir` served by nginx with
//! the origin's own segment bytes; `--hls-push` to a PUT target that fails now and then.
//! The nginx tests are skipped (with a message) only when nginx is not installed.

use std::collections::{BTreeMap, HashMap};
use std::io::{BufRead, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use fringecast_video::hls::parse_playlist;

struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        // SIGTERM first: nginx's master then stops its workers (SIGKILL would orphan them)
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        for _ in 0..50 {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One HTTP/1.1 request (`Connection: close`): status, head, body.
fn req(addr: &str, method: &str, path: &str, headers: &[&str]) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let extra: String = headers.iter().map(|h| format!("{h}\r\n")).collect();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{extra}Connection: close\r\n\r\n"
    )
    .unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).expect("read the response");
    let split = buf
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a response head");
    let head = String::from_utf8_lossy(&buf[..split]).into_owned();
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (status, head, buf[split + 4..].to_vec())
}

fn get(addr: &str, path: &str) -> (u16, String, Vec<u8>) {
    req(addr, "GET", path, &[])
}

/// The value of header `name` (lower case) in `head`, as sent.
fn header<'a>(head: &'a str, name: &str) -> Option<&'a str> {
    head.lines().find_map(|l| {
        let (n, v) = l.split_once(':')?;
        n.eq_ignore_ascii_case(name).then(|| v.trim())
    })
}

/// `fringecast serve --source sim:sphere` on a free loopback port, with extra arguments.
fn serve(extra: &[&str]) -> (Proc, String) {
    let (child, addr) = fringecast_testkit::serve::spawn(
        Command::new(assert_cmd::cargo::cargo_bin("fringecast"))
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--source",
                "sim:sphere",
                "--loop-frames",
                "4",
            ])
            .args(extra)
            .stderr(Stdio::null()),
    );
    (Proc(child), addr)
}

/// The playlist at `path` once it lists `n` segments.
fn playlist(addr: &str, path: &str, n: usize) -> String {
    for _ in 0..600 {
        let (st, _, body) = get(addr, path);
        if st == 200 {
            let p = String::from_utf8(body).unwrap();
            if p.matches("#EXTINF").count() >= n {
                return p;
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    panic!("no playlist with {n} segments at {addr}{path} in 120 s");
}

/// The origin's counter `name{stream="sphere",…label…}`.
fn metric(addr: &str, name: &str, label: &str) -> u64 {
    let (_, _, body) = get(addr, "/metrics");
    String::from_utf8(body)
        .unwrap()
        .lines()
        .find(|l| l.starts_with(&format!("{name}{{")) && l.contains(label))
        .and_then(|l| l.rsplit(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("no {name} {label} in /metrics"))
}

#[test]
fn the_origin_serves_cacheable_hls_and_the_init_message() {
    let (_p, o) = serve(&[]);
    let text = playlist(&o, "/hls/sphere/index.m3u8", 2);
    let (st, head, _) = get(&o, "/hls/sphere/index.m3u8");
    assert_eq!(st, 200);
    assert_eq!(
        header(&head, "content-type"),
        Some("application/vnd.apple.mpegurl")
    );
    // max-age: half the target duration, at least 1 s (never more than a segment)
    let (_, _, now) = get(&o, "/hls/sphere/index.m3u8");
    let target: u64 = String::from_utf8(now)
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("#EXT-X-TARGETDURATION:")?.parse().ok())
        .unwrap();
    assert_eq!(
        header(&head, "cache-control"),
        Some(format!("public, max-age={}", (target / 2).max(1)).as_str()),
        "target duration {target}"
    );
    assert_eq!(header(&head, "access-control-allow-origin"), Some("*"));
    assert!(header(&head, "etag").is_some() && header(&head, "last-modified").is_some());
    // every segment has a program date-time, in order
    let pdt: Vec<&str> = text
        .lines()
        .filter_map(|l| l.strip_prefix("#EXT-X-PROGRAM-DATE-TIME:"))
        .collect();
    let entries = parse_playlist(&text, 100).unwrap();
    assert_eq!(pdt.len(), entries.len(), "{text}");
    assert!(pdt.windows(2).all(|w| w[0] < w[1]), "{pdt:?}");
    assert!(pdt.iter().all(|d| d.len() == 24 && d.ends_with('Z')));
    // sequence numbers are unique across restarts: based on the server's start time
    assert!(entries[0].sequence > 10 * 1_700_000_000, "{text}");

    let seg = format!("/hls/sphere/{}", entries[0].uri);
    let (st, head, body) = get(&o, &seg);
    assert_eq!(st, 200, "{head}");
    assert_eq!(header(&head, "content-type"), Some("video/mp2t"));
    assert_eq!(
        header(&head, "cache-control"),
        Some("public, max-age=31536000, immutable")
    );
    assert_eq!(
        header(&head, "content-length"),
        Some(body.len().to_string().as_str())
    );
    assert_eq!(body[0], 0x47);
    let etag = header(&head, "etag").unwrap().to_string();
    // conditional requests
    let (st, _, b) = req(&o, "GET", &seg, &[&format!("If-None-Match: {etag}")]);
    assert_eq!((st, b.len()), (304, 0));
    let lm = header(&head, "last-modified").unwrap().to_string();
    let (st, _, _) = req(&o, "GET", &seg, &[&format!("If-Modified-Since: {lm}")]);
    assert_eq!(st, 304);
    // HEAD: the length, no body
    let (st, h, b) = req(&o, "HEAD", &seg, &[]);
    assert_eq!((st, b.len()), (200, 0));
    assert_eq!(
        header(&h, "content-length"),
        Some(body.len().to_string().as_str())
    );
    // ranges: the very bytes, 206; past the end, 416
    let (st, h, b) = req(&o, "GET", &seg, &["Range: bytes=188-375"]);
    assert_eq!(st, 206);
    assert_eq!(b, body[188..376]);
    assert_eq!(
        header(&h, "content-range"),
        Some(format!("bytes 188-375/{}", body.len()).as_str())
    );
    let (st, _, b) = req(&o, "GET", &seg, &["Range: bytes=-100"]);
    assert_eq!((st, b.as_slice()), (206, &body[body.len() - 100..]));
    let (st, h, _) = req(&o, "GET", &seg, &[&format!("Range: bytes={}-", body.len())]);
    assert_eq!(st, 416);
    assert_eq!(
        header(&h, "content-range"),
        Some(format!("bytes */{}", body.len()).as_str())
    );
    // a segment that is not there is not cached
    let (st, h, _) = get(&o, "/hls/sphere/seg_1.ts");
    assert_eq!(st, 404);
    assert_eq!(header(&h, "cache-control"), Some("no-store"));
    // CORS preflight
    let (st, h, _) = req(
        &o,
        "OPTIONS",
        &seg,
        &[
            "Origin: https://viewer.example",
            "Access-Control-Request-Method: GET",
            "Access-Control-Request-Headers: range",
        ],
    );
    assert_eq!(st, 204);
    assert!(header(&h, "access-control-allow-headers")
        .unwrap()
        .contains("Range"));

    // the init message over HTTP: the WebSocket's first message, byte for byte
    let (st, h, init) = get(&o, "/streams/sphere/init.json");
    assert_eq!(st, 200);
    assert_eq!(header(&h, "content-type"), Some("application/json"));
    assert_eq!(header(&h, "cache-control"), Some("public, max-age=5"));
    let (mut ws, _) = tungstenite::connect(format!("ws://{o}/ws/sphere")).unwrap();
    let first = ws.read().unwrap();
    assert_eq!(first.into_data().as_ref(), init.as_slice());
    let (st, _, _) = req(
        &o,
        "GET",
        "/streams/sphere/init.json",
        &[&format!("If-None-Match: {}", header(&h, "etag").unwrap())],
    );
    assert_eq!(st, 304);
    let (st, _, _) = get(&o, "/streams/nope/init.json");
    assert_eq!(st, 404);
}

#[test]
fn an_allow_origin_list_limits_the_cors_origins() {
    let (_p, o) = serve(&["--allow-origin", "https://good.example"]);
    let (_, h, _) = req(
        &o,
        "GET",
        "/streams/sphere/init.json",
        &["Origin: https://good.example"],
    );
    assert_eq!(
        header(&h, "access-control-allow-origin"),
        Some("https://good.example")
    );
    assert_eq!(header(&h, "vary"), Some("Origin"));
    let (_, h, _) = req(
        &o,
        "GET",
        "/streams/sphere/init.json",
        &["Origin: https://evil.example"],
    );
    assert_eq!(header(&h, "access-control-allow-origin"), None);
}

fn nginx() -> Option<PathBuf> {
    ["/usr/sbin/nginx", "/usr/bin/nginx"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.is_file())
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// nginx from the repository's template in front of `origin`, serving `hls_dir` at
/// /published/: the process (stopped on drop) and its address.
fn start_nginx(bin: &Path, prefix: &Path, origin: &str, hls_dir: &Path) -> (Proc, String) {
    let template = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy/nginx/fringecast-cache.conf.template"),
    )
    .unwrap();
    let listen = format!("127.0.0.1:{}", free_port());
    // (as root, the workers would otherwise run as nobody, who cannot write the prefix;
    // nginx ignores `user` when not root)
    let conf = format!("user root;\n{template}")
        .replace("@PREFIX@", &prefix.display().to_string())
        .replace("@LISTEN@", &listen)
        .replace("@ORIGIN@", origin)
        .replace("@HLS_DIR@", &hls_dir.display().to_string());
    let path = prefix.join("nginx.conf");
    std::fs::write(&path, conf).unwrap();
    let child = Command::new(bin)
        .arg("-p")
        .arg(prefix)
        .arg("-c")
        .arg(&path)
        .args(["-g", "daemon off;"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let p = Proc(child);
    for _ in 0..300 {
        if TcpStream::connect(&listen).is_ok() {
            return (p, listen);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let log = std::fs::read_to_string(prefix.join("error.log")).unwrap_or_default();
    panic!("nginx did not listen on {listen}: {log}");
}

/// One HLS client through `addr` for `polls` playlist polls 250 ms apart: segments fetched
/// (sequence → bytes length), errors, how far its last fetched sequence is behind the origin's
/// live edge read the moment it stops, playlist polls made. The edge is read per client, not
/// after every client has stopped: on a loaded machine the threads end seconds apart.
fn client(addr: &str, origin: &str, polls: usize) -> (BTreeMap<u64, usize>, u64, u64, u64) {
    let mut got = BTreeMap::new();
    let (mut errors, mut next, mut made) = (0, None::<u64>, 0);
    for _ in 0..polls {
        let (st, _, body) = get(addr, "/hls/sphere/index.m3u8");
        made += 1;
        if st != 200 {
            errors += 1;
            continue;
        }
        let entries = parse_playlist(&String::from_utf8_lossy(&body), 100).unwrap();
        let edge = entries.last().unwrap().sequence;
        for e in &entries {
            if e.sequence < *next.get_or_insert(edge) {
                continue;
            }
            let (st, _, b) = get(addr, &format!("/hls/sphere/{}", e.uri));
            if st == 200 && b.first() == Some(&0x47) {
                got.insert(e.sequence, b.len());
            } else {
                errors += 1;
            }
            next = Some(e.sequence + 1);
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    let last = next.unwrap_or(0).saturating_sub(1);
    let live = parse_playlist(&playlist(origin, "/hls/sphere/index.m3u8", 1), 100).unwrap();
    let edge = live.last().unwrap().sequence;
    (got, errors, edge.saturating_sub(last), made)
}

#[test]
fn behind_nginx_the_origin_sees_each_segment_once_and_a_playlist_per_max_age() {
    let Some(bin) = nginx() else {
        eprintln!("SKIPPED: nginx is not installed (scripts/install-deps.sh installs nginx-light)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let published = tmp.path().join("published");
    let (_origin, o) = serve(&["--hls-dir", published.to_str().unwrap()]);
    let prefix = tmp.path().join("nginx");
    std::fs::create_dir_all(&prefix).unwrap();
    let (_nginx, n) = start_nginx(&bin, &prefix, &o, &published);
    playlist(&n, "/hls/sphere/index.m3u8", 2);

    let p0 = metric(&o, "fringecast_hls_requests_total", "kind=\"playlist\"");
    let s0 = metric(&o, "fringecast_hls_requests_total", "kind=\"segment\"");
    let t0 = Instant::now();
    const CLIENTS: usize = 20;
    const POLLS: usize = 40;
    let threads: Vec<_> = (0..CLIENTS)
        .map(|_| {
            let (n, o) = (n.clone(), o.clone());
            std::thread::spawn(move || client(&n, &o, POLLS))
        })
        .collect();
    let results: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    let secs = t0.elapsed().as_secs_f64();
    let playlist_requests = metric(&o, "fringecast_hls_requests_total", "kind=\"playlist\"") - p0;
    let segment_requests = metric(&o, "fringecast_hls_requests_total", "kind=\"segment\"") - s0;

    // every client played: no errors, segments in a row, at the live edge at the end (the
    // cached playlist may be up to its 1 s max-age old, plus a 250 ms poll, plus one segment)
    let mut distinct = BTreeMap::new();
    let mut polls = 0;
    for (got, errors, behind, made) in &results {
        assert_eq!(*errors, 0, "a client had errors");
        assert!(got.len() >= 3, "a client got {} segments", got.len());
        let seqs: Vec<u64> = got.keys().copied().collect();
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "gaps: {seqs:?}");
        assert!(
            *behind <= 3,
            "a client ended {behind} segments behind the origin's live edge"
        );
        distinct.extend(got.iter().map(|(k, v)| (*k, *v)));
        polls += made;
    }
    eprintln!(
        "{CLIENTS} clients, {secs:.1} s: {polls} playlist polls and {} segment downloads reached nginx; \
         the origin saw {playlist_requests} playlist and {segment_requests} segment requests for {} distinct segments",
        results.iter().map(|r| r.0.len()).sum::<usize>(),
        distinct.len()
    );
    // about one origin request per segment (the cache lock collapses simultaneous misses),
    // however many clients fetched it; without cache headers it would be CLIENTS per segment
    assert!(
        segment_requests as usize <= distinct.len() + 2,
        "{segment_requests} origin segment requests for {} segments",
        distinct.len()
    );
    // about one playlist request per max-age (1 s), not one per poll: the 20 clients polled
    // 4 times a second each
    assert!(
        (playlist_requests as f64) <= secs * 2.0 + 4.0,
        "{playlist_requests} origin playlist requests in {secs:.1} s"
    );
    assert!(
        playlist_requests * 10 < polls,
        "{playlist_requests} of {polls} polls reached the origin"
    );

    // the init message and a WebSocket session through nginx
    let (st, h, init) = get(&n, "/streams/sphere/init.json");
    assert_eq!(st, 200, "{h}");
    let (mut ws, _) = tungstenite::connect(format!("ws://{n}/ws/sphere")).unwrap();
    let first = ws.read().unwrap();
    assert_eq!(first.into_data().as_ref(), init.as_slice());
    ws.send(tungstenite::Message::Text(
        r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
    ))
    .unwrap();
    let unit = loop {
        match ws.read().unwrap() {
            tungstenite::Message::Binary(b) => break b,
            _ => continue,
        }
    };
    assert!(unit.len() > 16);

    // the published --hls-dir through nginx: the origin's own segments, byte for byte
    let text = playlist(&n, "/published/sphere/index.m3u8", 2);
    let entries = parse_playlist(&text, 100).unwrap();
    assert!(text.contains("#EXT-X-PROGRAM-DATE-TIME:"));
    let mut same = 0;
    for e in &entries {
        let (st, h, from_dir) = get(&n, &format!("/published/sphere/{}", e.uri));
        if st != 200 {
            continue; // removed from the window meanwhile
        }
        assert_eq!(header(&h, "content-type"), Some("video/mp2t"));
        assert_eq!(
            header(&h, "cache-control"),
            Some("public, max-age=31536000, immutable")
        );
        let (st, _, from_origin) = get(&o, &format!("/hls/sphere/{}", e.uri));
        if st == 200 {
            assert_eq!(from_dir, from_origin, "{}", e.uri);
            same += 1;
        }
    }
    assert!(
        same >= 1,
        "no published segment was still at the origin: {text}"
    );
    let (st, _, dir_init) = get(&n, "/published/sphere/init.json");
    assert_eq!((st, dir_init), (200, init));
    // the window is bounded on disk: the playlist's segments, GRACE more, and the one just
    // written before the oldest is removed; besides them init.json, index.m3u8 and at most one
    // temp file being renamed into place (CI once counted 12 files here, which is that peak)
    let names: Vec<String> = std::fs::read_dir(published.join("sphere"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let segments = names
        .iter()
        .filter(|n| n.ends_with(".ts") && !n.starts_with('.'))
        .count();
    let window = fringecast_stream::StreamConfig::default().hls_window;
    assert!(
        segments <= window + fringecast_stream::publish::GRACE + 1,
        "{segments} segments on disk for a window of {window}: {names:?}"
    );
    assert!(
        names.len() - segments <= 3 && names.iter().any(|n| n == "index.m3u8"),
        "{names:?}"
    );
}

/// A PUT/DELETE target on loopback that refuses every third request with a 500.
fn put_target() -> (String, Arc<Mutex<HashMap<String, Vec<u8>>>>) {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr: SocketAddr = l.local_addr().unwrap();
    let files = Arc::new(Mutex::new(HashMap::new()));
    let f = files.clone();
    std::thread::spawn(move || {
        for (k, s) in l.incoming().enumerate() {
            let Ok(mut s) = s else { continue };
            let mut r = std::io::BufReader::new(s.try_clone().unwrap());
            let mut line = String::new();
            if r.read_line(&mut line).is_err() {
                continue;
            }
            let mut len = 0usize;
            loop {
                let mut h = String::new();
                if r.read_line(&mut h).is_err() || h.trim().is_empty() {
                    break;
                }
                if let Some(v) = h.to_ascii_lowercase().strip_prefix("content-length:") {
                    len = v.trim().parse().unwrap_or(0);
                }
            }
            let mut body = vec![0; len];
            if r.read_exact(&mut body).is_err() {
                continue;
            }
            let mut parts = line.split_whitespace();
            let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
            let status = if k % 3 == 2 {
                "500 Internal Server Error"
            } else {
                let mut m = f.lock().unwrap();
                match method {
                    "PUT" => {
                        m.insert(path.to_string(), body);
                    }
                    "DELETE" => {
                        m.remove(path);
                    }
                    _ => {}
                }
                "201 Created"
            };
            let _ = write!(
                s,
                "HTTP/1.1 {status}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
            );
        }
    });
    (format!("http://{addr}/live"), files)
}

#[test]
fn hls_push_uploads_the_segments_and_retries_a_failing_target() {
    let (url, files) = put_target();
    let (_p, o) = serve(&["--hls-push", &url]);
    playlist(&o, "/hls/sphere/index.m3u8", 4);
    // the uploads catch up with the origin's window
    let mut checked = 0;
    for _ in 0..300 {
        let text = String::from_utf8(get(&o, "/hls/sphere/index.m3u8").2).unwrap();
        let pushed = files.lock().unwrap().clone();
        checked = 0;
        for e in parse_playlist(&text, 100).unwrap() {
            let (st, _, bytes) = get(&o, &format!("/hls/sphere/{}", e.uri));
            if let (200, Some(up)) = (st, pushed.get(&format!("/live/sphere/{}", e.uri))) {
                assert_eq!(*up, bytes, "{}", e.uri);
                checked += 1;
            }
        }
        if checked >= 2 && pushed.contains_key("/live/sphere/index.m3u8") {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(
        checked >= 2,
        "fewer than 2 pushed segments match the origin's"
    );
    let pushed = files.lock().unwrap().clone();
    let init = get(&o, "/streams/sphere/init.json").2;
    assert_eq!(pushed.get("/live/sphere/init.json"), Some(&init));
    let listed = parse_playlist(
        &String::from_utf8(pushed["/live/sphere/index.m3u8"].clone()).unwrap(),
        100,
    )
    .unwrap();
    assert!(listed.len() >= 2);
    // every third request failed and was retried; old segments were deleted
    assert!(metric(&o, "fringecast_publish_retries_total", "target=\"push0\"") >= 1);
    for _ in 0..300 {
        if metric(&o, "fringecast_publish_removed_total", "target=\"push0\"") >= 1 {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(metric(&o, "fringecast_publish_removed_total", "target=\"push0\"") >= 1);
    let segs = files
        .lock()
        .unwrap()
        .keys()
        .filter(|k| k.ends_with(".ts"))
        .count();
    assert!(segs <= 6 + 2 + 1, "{segs} segments left on the target");
}

#[test]
fn a_stalled_push_target_never_stalls_the_stream() {
    // accepts connections and never answers
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let held = Arc::new(Mutex::new(Vec::new()));
    let h = held.clone();
    std::thread::spawn(move || {
        for s in l.incoming().flatten() {
            h.lock().unwrap().push(s);
        }
    });
    let (_p, o) = serve(&["--hls-push", &format!("http://{addr}/x")]);
    // the origin's own HLS goes on well past the publisher's queue of 8 segments…
    let first =
        parse_playlist(&playlist(&o, "/hls/sphere/index.m3u8", 1), 100).unwrap()[0].sequence;
    let mut last = first;
    for _ in 0..900 {
        let text = playlist(&o, "/hls/sphere/index.m3u8", 1);
        last = parse_playlist(&text, 100).unwrap().last().unwrap().sequence;
        if last >= first + 12
            && metric(&o, "fringecast_publish_dropped_total", "target=\"push0\"") >= 1
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(last >= first + 12, "the stream stopped at segment {last}");
    // …while the stalled publisher dropped the oldest pending segments
    assert!(metric(&o, "fringecast_publish_dropped_total", "target=\"push0\"") >= 1);
    assert_eq!(
        metric(&o, "fringecast_publish_segments_total", "target=\"push0\""),
        0
    );
}

#[test]
fn fmp4_hls_dir_publishes_an_init_segment_and_m4s_segments_that_decode() {
    let tmp = tempfile::tempdir().unwrap();
    let published = tmp.path().join("published");
    // LL-HLS on the origin; a directory gets the plain fMP4 playlist (a file server cannot
    // hold blocking reloads)
    let (_origin, o) = serve(&["--ll-hls", "--hls-dir", published.to_str().unwrap()]);
    let live = playlist(&o, "/hls/sphere/index.m3u8", 2);
    assert!(live.contains("#EXT-X-PART:"), "{live}");
    let dir = published.join("sphere");
    let mut text = String::new();
    for _ in 0..300 {
        text = std::fs::read_to_string(dir.join("index.m3u8")).unwrap_or_default();
        if text.matches("#EXTINF").count() >= 3 {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(text.contains("#EXT-X-VERSION:7\n"), "{text}");
    assert!(
        !text.contains("#EXT-X-PART") && !text.contains("PRELOAD-HINT"),
        "{text}"
    );
    let p = fringecast_video::hls::parse_media_playlist(&text, 100).unwrap();
    let map = p.map.clone().expect("EXT-X-MAP");
    assert!(map.starts_with("init_") && map.ends_with(".mp4"), "{map}");
    // a snapshot of what the playlist names (the publisher goes on removing old segments)
    let copy = tmp.path().join("copy");
    std::fs::create_dir_all(&copy).unwrap();
    std::fs::write(copy.join("index.m3u8"), &text).unwrap();
    for f in p
        .entries
        .iter()
        .map(|e| e.uri.clone())
        .chain([map, "init.json".to_string()])
    {
        assert!(
            f.ends_with(".m4s") || f.ends_with(".mp4") || f == "init.json",
            "{f}"
        );
        std::fs::copy(dir.join(&f), copy.join(&f)).unwrap();
    }
    let out = tmp.path().join("out");
    let st = Command::new(assert_cmd::cargo::cargo_bin("fringecast"))
        .args(["decode"])
        .arg(copy.join("index.m3u8"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let frames = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".ply")
        })
        .count();
    assert!(
        frames >= 2 * 25,
        "{frames} frames decoded from {} segments",
        p.entries.len()
    );
}

#[test]
fn hls_dir_publishes_a_whole_ladder_each_rendition_in_its_folder_and_the_master_playlist() {
    let tmp = tempfile::tempdir().unwrap();
    let published = tmp.path().join("published");
    let (_origin, o) = serve(&["--ladder", "--hls-dir", published.to_str().unwrap()]);
    let dir = published.join("sphere");
    let mut master = String::new();
    for _ in 0..600 {
        master = std::fs::read_to_string(dir.join("master.m3u8")).unwrap_or_default();
        if master.contains("#EXT-X-STREAM-INF") {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    // the master playlist's rows name the three playlists, relative to it, as the server's own
    let uris: Vec<&str> = master
        .lines()
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect();
    assert_eq!(
        uris,
        ["index.m3u8", "high/index.m3u8", "cellular/index.m3u8"],
        "{master}"
    );
    let (st, _, served) = get(&o, "/hls/sphere/master.m3u8");
    assert_eq!(st, 200);
    // the same text as the server's own, but for the rates (measured at each moment)
    let unrated = |t: &str| -> String {
        let mut parts = t.split("BANDWIDTH=");
        let mut out = parts.next().unwrap_or_default().to_string();
        for p in parts {
            out.push_str("BANDWIDTH=_");
            out.push_str(p.trim_start_matches(|c: char| c.is_ascii_digit()));
        }
        out
    };
    assert_eq!(
        unrated(&master),
        unrated(&String::from_utf8(served).unwrap())
    );
    // every rendition's published playlist names segments that are there, byte for byte the
    // origin's; every rendition's segment N is the same frames (same sequence numbers)
    let mut seqs = Vec::new();
    for folder in ["", "high/", "cellular/"] {
        let text = std::fs::read_to_string(dir.join(format!("{folder}index.m3u8"))).unwrap();
        let p = parse_playlist(&text, 100).unwrap();
        let e = p.last().unwrap_or_else(|| panic!("{folder}: {text}"));
        let bytes = std::fs::read(dir.join(format!("{folder}{}", e.uri))).unwrap();
        let (st, _, origin) = get(&o, &format!("/hls/sphere/{folder}{}", e.uri));
        // (200 while the segment is in the origin's window, which it just entered)
        assert_eq!(st, 200, "{folder}{}", e.uri);
        assert!(bytes == origin, "{folder}{}: not the origin's bytes", e.uri);
        seqs.push(e.sequence);
    }
    assert!(
        seqs.iter().max().unwrap() - seqs.iter().min().unwrap() <= 2,
        "renditions far apart: {seqs:?}"
    );
    assert!(dir.join("init.json").is_file());
    assert!(!dir.join("high/init.json").exists());
    // one publisher's counters for the whole ladder
    assert!(metric(&o, "fringecast_publish_segments_total", "target=\"dir0\"") >= 3);
}

/// The preload hint of an LL-HLS playlist: (segment, part).
fn hint(text: &str) -> (u64, u32) {
    text.lines()
        .find_map(|l| l.strip_prefix("#EXT-X-PRELOAD-HINT:TYPE=PART,URI=\"part_"))
        .and_then(|r| r.strip_suffix(".m4s\""))
        .and_then(|r| r.split_once('_'))
        .map(|(a, b)| (a.parse().unwrap(), b.parse().unwrap()))
        .unwrap_or_else(|| panic!("no preload hint in\n{text}"))
}

#[test]
fn ll_hls_behind_nginx_blocking_reloads_collapse_to_one_origin_request_per_part() {
    let Some(bin) = nginx() else {
        eprintln!("SKIPPED: nginx is not installed (scripts/install-deps.sh installs nginx-light)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (_origin, o) = serve(&["--ll-hls"]);
    let prefix = tmp.path().join("nginx");
    std::fs::create_dir_all(&prefix).unwrap();
    let (_nginx, n) = start_nginx(&bin, &prefix, &o, tmp.path());
    playlist(&n, "/hls/sphere/index.m3u8", 2);
    let part0 = metric(&o, "fringecast_hls_requests_total", "kind=\"part\"");
    let pl0 = metric(&o, "fringecast_hls_requests_total", "kind=\"playlist\"");
    // Clients as hls.js plays LL-HLS: ask for the hinted part with a blocking reload, then
    // fetch the part, and again; 20 parts each (about 4 s).
    const CLIENTS: usize = 10;
    const STEPS: usize = 20;
    let threads: Vec<_> = (0..CLIENTS)
        .map(|_| {
            let n = n.clone();
            std::thread::spawn(move || {
                let (_, _, body) = get(&n, "/hls/sphere/index.m3u8");
                let (mut msn, mut k) = hint(&String::from_utf8(body).unwrap());
                let mut got = Vec::new();
                for _ in 0..STEPS {
                    let (st, h, body) = get(
                        &n,
                        &format!("/hls/sphere/index.m3u8?_HLS_msn={msn}&_HLS_part={k}"),
                    );
                    assert_eq!(st, 200, "{h}");
                    let text = String::from_utf8(body).unwrap();
                    let uri = format!("part_{msn}_{k}.m4s");
                    assert!(
                        text.contains(&format!("URI=\"{uri}\"")),
                        "{uri} not in\n{text}"
                    );
                    let (st, h, part) = get(&n, &format!("/hls/sphere/{uri}"));
                    assert!(st == 200 && !part.is_empty(), "{uri}: {h}");
                    got.push((msn, k, part.len()));
                    (msn, k) = hint(&text);
                }
                got
            })
        })
        .collect();
    let results: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    let parts = metric(&o, "fringecast_hls_requests_total", "kind=\"part\"") - part0;
    let playlists = metric(&o, "fringecast_hls_requests_total", "kind=\"playlist\"") - pl0;
    let mut distinct = BTreeMap::new();
    for r in &results {
        // in order, none skipped: each step is the part after the one before
        assert!(
            r.windows(2).all(|w| (w[1].0, w[1].1) > (w[0].0, w[0].1)),
            "{r:?}"
        );
        for (m, k, len) in r {
            // every client got the same bytes for the same part
            assert_eq!(*distinct.entry((*m, *k)).or_insert(*len), *len);
        }
    }
    eprintln!(
        "{CLIENTS} LL-HLS clients × {STEPS} parts through nginx: the origin saw {parts} part and \
         {playlists} playlist requests for {} distinct parts",
        distinct.len()
    );
    // one origin request per part (and per blocking playlist URL), however many clients:
    // the cache lock collapses the simultaneous misses
    assert!(
        parts as usize <= distinct.len() + 2,
        "{parts} for {} parts",
        distinct.len()
    );
    assert!(
        (playlists as usize) < CLIENTS * STEPS / 3,
        "{playlists} origin playlist requests for {} client reloads",
        CLIENTS * STEPS
    );
}
