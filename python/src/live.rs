//! `fringecast.Live`: a client of a live `fringecast serve` stream (docs/streaming.md): the
//! WebSocket init message, then the low-latency channel, each access unit decoded to 3D as it
//! comes (H.264 through FFmpeg with slice threads only, so every unit gives its frame at once,
//! or PNG frames). Blocking reads on a plain `TcpStream` (tungstenite), the GIL released while
//! waiting; Ctrl-C is noticed within [`POLL`].

use std::io::ErrorKind;
use std::net::{Shutdown, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use fringecast_codec::{CodecParams, Decoder as FrameDecoder, EncodedImage, Limits};
use fringecast_core::Calibration as CoreCalibration;
use fringecast_geometry::Frame3d;
use fringecast_video::H264Decoder;
use pyo3::prelude::*;
use tungstenite::client::IntoClientRequest;
use tungstenite::handshake::HandshakeError;
use tungstenite::http::{HeaderValue, Uri};
use tungstenite::{Message, WebSocket};

use super::{input, Calibration, Error, Frame, Owned, Res};

/// How often a blocked read looks at Python's signals (Ctrl-C) and at the deadline.
const POLL: Duration = Duration::from_millis(100);
/// The binary access-unit header (`fringecast_stream::protocol::AU_HEADER`).
const AU_HEADER: usize = 24;
const FLAG_CONFIG: u8 = 2;
const FLAG_PNG: u8 = 4;
/// Largest message accepted from the server (a 4K PNG frame fits many times over).
const MAX_MESSAGE: usize = 256 << 20;

fn stream_err(msg: impl Into<String>) -> Error {
    Error::Stream(msg.into())
}

/// A `ws://HOST:PORT/ws/STREAM` URL, checked.
fn parse_url(url: &str) -> Res<(Uri, String, u16)> {
    let expected = "expected ws://HOST:PORT/ws/STREAM (the `websocket` of GET /streams)";
    let uri: Uri = url
        .parse()
        .map_err(|e| Error::Input(format!("{url:?} is not a URL ({e}): {expected}")))?;
    match uri.scheme_str() {
        Some("ws") => {}
        Some("wss") => {
            return Err(Error::Input(format!(
                "{url}: wss:// (TLS) is not supported by this client: connect to the server's \
                 plain ws:// address ({expected})"
            )))
        }
        Some(s) => return Err(Error::Input(format!("{url}: scheme {s}://, {expected}"))),
        None => return Err(Error::Input(format!("{url:?}: no scheme, {expected}"))),
    }
    let host = uri
        .host()
        .filter(|h| !h.is_empty())
        .ok_or_else(|| Error::Input(format!("{url}: no host, {expected}")))?
        .trim_start_matches('[')
        .trim_end_matches(']')
        .to_string();
    if uri.path().trim_matches('/').is_empty() {
        return Err(Error::Input(format!("{url}: names no stream, {expected}")));
    }
    let port = uri.port_u16().unwrap_or(80);
    Ok((uri, host, port))
}

fn timed_out(e: &std::io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
}

/// Python's pending signals (KeyboardInterrupt), checked with the GIL taken for a moment.
fn signals() -> PyResult<()> {
    Python::attach(|py| py.check_signals())
}

enum Video {
    H264(Box<H264Decoder>),
    Png,
}

struct State {
    ws: Option<WebSocket<TcpStream>>,
    video: Video,
    decoder: FrameDecoder,
    image: EncodedImage,
    frame: Frame3d,
    limits: Limits,
    params: CodecParams,
    index: Option<u64>,
    capture_us: Option<u64>,
    dropped: u64,
    state: String,
    reason: Option<String>,
    /// Why the stream ended (every later read raises it again).
    ended: Option<String>,
}

/// What one read gave.
enum Step {
    Frame(Owned),
    More,
}

/// A live 3D stream of `fringecast serve`: connect to `ws://HOST:PORT/ws/STREAM`, then iterate
/// for `Frame`s, decoded as the units arrive (from the next key frame on).
#[pyclass(module = "fringecast._native", frozen)]
pub(crate) struct Live {
    url: String,
    stream: String,
    width: usize,
    height: usize,
    fps: f64,
    codec: String,
    init: String,
    calibration: CoreCalibration,
    timeout: Option<Duration>,
    /// A second handle on the socket: `close()` shuts it down under a blocked read.
    socket: Mutex<Option<TcpStream>>,
    closed: AtomicBool,
    state: Mutex<State>,
}

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Live")
            .field("url", &self.url)
            .field("width", &self.width)
            .field("height", &self.height)
            .finish_non_exhaustive()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn seconds(what: &str, s: Option<f64>) -> Res<Option<Duration>> {
    match s {
        None => Ok(None),
        Some(v) if v.is_finite() && v > 0.0 && v < 1e9 => Ok(Some(Duration::from_secs_f64(v))),
        Some(v) => Err(Error::Input(format!(
            "{what} is {v}, expected a positive number of seconds or None"
        ))),
    }
}

/// Connect, read and check the init message, subscribe to the low-latency channel.
fn connect(url: &str, token: Option<&str>, timeout: Option<Duration>) -> PyResult<Live> {
    let (uri, host, port) = parse_url(url)?;
    let deadline = timeout.map(|t| Instant::now() + t);
    let left =
        |deadline: Option<Instant>| deadline.map(|d| d.saturating_duration_since(Instant::now()));
    let addrs: Vec<_> = (host.as_str(), port)
        .to_socket_addrs()
        .map_err(|e| stream_err(format!("{url}: cannot resolve {host}: {e}")))?
        .collect();
    let mut last = None;
    let mut tcp = None;
    for a in &addrs {
        let r = match left(deadline) {
            Some(t) if t.is_zero() => break,
            Some(t) => TcpStream::connect_timeout(a, t),
            None => TcpStream::connect(a),
        };
        match r {
            Ok(s) => {
                tcp = Some(s);
                break;
            }
            Err(e) => last = Some(e),
        }
    }
    let tcp = match (tcp, last) {
        (Some(s), _) => s,
        (None, Some(e)) if timed_out(&e) => {
            return Err(Error::Timeout(format!("{url}: no connection within the timeout")).into())
        }
        (None, Some(e)) => {
            return Err(stream_err(format!(
                "{url}: cannot connect ({e}): is `fringecast serve` running there?"
            ))
            .into())
        }
        (None, None) => {
            return Err(stream_err(format!("{url}: {host} resolves to no address")).into())
        }
    };
    let _ = tcp.set_nodelay(true);
    tcp.set_read_timeout(Some(POLL))
        .and_then(|()| tcp.set_write_timeout(Some(POLL)))
        .map_err(|e| stream_err(format!("{url}: {e}")))?;
    let handle = tcp
        .try_clone()
        .map_err(|e| stream_err(format!("{url}: {e}")))?;
    let mut req = uri
        .clone()
        .into_client_request()
        .map_err(|e| Error::Input(format!("{url}: {e}")))?;
    if let Some(t) = token {
        let v = HeaderValue::from_str(&format!("Bearer {t}")).map_err(|_| {
            Error::Input("token holds characters an HTTP header cannot carry".into())
        })?;
        req.headers_mut().insert("authorization", v);
    }
    let cfg = tungstenite::protocol::WebSocketConfig::default()
        .max_message_size(Some(MAX_MESSAGE))
        .max_frame_size(Some(MAX_MESSAGE));
    let mut hs = tungstenite::client::client_with_config(req, tcp, Some(cfg));
    let mut ws = loop {
        match hs {
            Ok((ws, _)) => break ws,
            Err(HandshakeError::Interrupted(mid)) => {
                signals()?;
                if left(deadline).is_some_and(|t| t.is_zero()) {
                    return Err(Error::Timeout(format!(
                        "{url}: the WebSocket handshake did not finish within the timeout \
                         (not a fringecast server?)"
                    ))
                    .into());
                }
                hs = mid.handshake();
            }
            Err(HandshakeError::Failure(e)) => return Err(handshake_error(url, token, e).into()),
        }
    };
    // the init message
    let first = loop {
        match ws.read() {
            Ok(Message::Text(t)) => break t.to_string(),
            Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_)) => continue,
            Ok(Message::Binary(_)) => {
                return Err(stream_err(format!(
                    "{url}: not a fringecast stream: the first message is binary, expected the \
                     init message (JSON text, docs/streaming.md)"
                ))
                .into())
            }
            Ok(Message::Close(c)) => {
                return Err(stream_err(format!(
                    "{url}: the server closed the connection before the init message{}",
                    c.map(|c| format!(" ({} {})", u16::from(c.code), c.reason))
                        .unwrap_or_default()
                ))
                .into())
            }
            Err(tungstenite::Error::Io(e)) if timed_out(&e) => {
                signals()?;
                if left(deadline).is_some_and(|t| t.is_zero()) {
                    return Err(Error::Timeout(format!(
                        "{url}: no init message within the timeout (not a fringecast server?)"
                    ))
                    .into());
                }
            }
            Err(e) => return Err(stream_err(format!("{url}: before the init message: {e}")).into()),
        }
    };
    let init: serde_json::Value = serde_json::from_str(&first).map_err(|_| {
        stream_err(format!(
            "{url}: not a fringecast stream: the first message is not JSON, expected the init \
             message (docs/streaming.md)"
        ))
    })?;
    if init.get("type").and_then(|t| t.as_str()) != Some("init") {
        return Err(stream_err(format!(
            "{url}: not a fringecast stream: the first message is not the init message \
             (expected \"type\": \"init\")"
        ))
        .into());
    }
    let protocol = init.get("protocol").and_then(|p| p.as_u64());
    if protocol != Some(1) {
        return Err(stream_err(format!(
            "{url}: protocol version {}, this client speaks 1",
            protocol.map_or("(none)".into(), |p| p.to_string())
        ))
        .into());
    }
    let field = |name: &str| {
        init.get(name)
            .cloned()
            .ok_or_else(|| stream_err(format!("{url}: the init message has no {name:?}")))
    };
    let params: CodecParams = serde_json::from_value(field("encoding")?)
        .map_err(|e| stream_err(format!("{url}: the init message's encoding: {e}")))?;
    let calibration: CoreCalibration = serde_json::from_value(field("calibration")?)
        .map_err(|e| stream_err(format!("{url}: the init message's calibration: {e}")))?;
    calibration
        .validate()
        .map_err(|e| stream_err(format!("{url}: the init message's calibration: {e}")))?;
    let codec = field("codec")?
        .get("name")
        .and_then(|n| n.as_str())
        .unwrap_or_default()
        .to_string();
    let g = params.layout.geometry(params.width, params.height);
    let video = match codec.as_str() {
        "h264" => Video::H264(Box::new(
            H264Decoder::with_options(g.image_width, g.image_height, g.channels, true)
                .map_err(input)?,
        )),
        "png" => Video::Png,
        other => {
            return Err(stream_err(format!(
                "{url}: codec {other:?}, this client decodes \"h264\" and \"png\""
            ))
            .into())
        }
    };
    let decoder = FrameDecoder::new(&calibration, &params).map_err(input)?;
    let stream = init
        .get("stream")
        .and_then(|s| s.as_str())
        .unwrap_or_default()
        .to_string();
    let fps = init.get("fps").and_then(|f| f.as_f64()).unwrap_or(0.0);
    let sub = Message::Text(r#"{"type":"subscribe","channel":"lowlatency"}"#.into());
    let mut r = ws.send(sub);
    loop {
        match r {
            Ok(()) => break,
            Err(tungstenite::Error::Io(e)) if timed_out(&e) => {
                signals()?;
                if left(deadline).is_some_and(|t| t.is_zero()) {
                    return Err(Error::Timeout(format!(
                        "{url}: cannot subscribe within the timeout"
                    ))
                    .into());
                }
                r = ws.flush();
            }
            Err(e) => return Err(stream_err(format!("{url}: subscribing: {e}")).into()),
        }
    }
    Ok(Live {
        url: url.to_string(),
        stream,
        width: params.width,
        height: params.height,
        fps,
        codec,
        init: first,
        calibration,
        timeout,
        socket: Mutex::new(Some(handle)),
        closed: AtomicBool::new(false),
        state: Mutex::new(State {
            ws: Some(ws),
            video,
            decoder,
            image: EncodedImage::default(),
            frame: Frame3d::new(params.width, params.height),
            limits: Limits::default(),
            params,
            index: None,
            capture_us: None,
            dropped: 0,
            state: "live".into(),
            reason: None,
            ended: None,
        }),
    })
}

fn handshake_error(url: &str, token: Option<&str>, e: tungstenite::Error) -> Error {
    match e {
        tungstenite::Error::Http(resp) => {
            let status = resp.status().as_u16();
            let body = resp
                .body()
                .as_deref()
                .map(|b| {
                    String::from_utf8_lossy(&b[..b.len().min(200)])
                        .trim()
                        .to_string()
                })
                .unwrap_or_default();
            let why = match (status, token) {
                (401, None) => "the server wants a token: pass token=".to_string(),
                (401, Some(_)) => "the server refused the token".to_string(),
                (403, _) => "this origin may not connect (the server's --allow-origin)".to_string(),
                (404, _) => "no such stream (GET /streams lists them), or not a fringecast server"
                    .to_string(),
                (429, _) => "too many connections from this address".to_string(),
                _ => "not a fringecast stream's WebSocket".to_string(),
            };
            let body = if body.is_empty() {
                String::new()
            } else {
                format!("; it said {body:?}")
            };
            Error::Stream(format!("{url}: HTTP {status}: {why}{body}"))
        }
        tungstenite::Error::Io(e) if timed_out(&e) => {
            Error::Timeout(format!("{url}: the WebSocket handshake timed out"))
        }
        e => Error::Stream(format!(
            "{url}: the WebSocket handshake failed ({e}): not a fringecast server?"
        )),
    }
}

impl State {
    /// Read one message and act on it.
    fn step(&mut self, url: &str) -> Res<Step> {
        let Some(ws) = self.ws.as_mut() else {
            return Err(stream_err(format!("{url}: closed")));
        };
        let msg = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e)) if timed_out(&e) => return Ok(Step::More),
            Err(
                tungstenite::Error::ConnectionClosed
                | tungstenite::Error::AlreadyClosed
                | tungstenite::Error::Protocol(
                    tungstenite::error::ProtocolError::ResetWithoutClosingHandshake,
                ),
            ) => return Err(self.end(url, "the server closed the connection".into())),
            Err(tungstenite::Error::Io(e)) => {
                return Err(self.end(url, format!("the connection broke ({e})")))
            }
            Err(e) => return Err(self.end(url, format!("the connection failed ({e})"))),
        };
        match msg {
            Message::Binary(b) => self.unit(url, &b),
            Message::Text(t) => self.text(url, t.as_str()).map(|()| Step::More),
            Message::Close(c) => Err(self.end(
                url,
                format!(
                    "the server closed the stream{}",
                    c.map(|c| format!(" ({} {})", u16::from(c.code), c.reason))
                        .unwrap_or_default()
                ),
            )),
            Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => Ok(Step::More),
        }
    }

    fn end(&mut self, url: &str, why: String) -> Error {
        let msg = format!("{url}: stream ended: {why}");
        self.ended = Some(msg.clone());
        self.ws = None;
        Error::Stream(msg)
    }

    fn text(&mut self, url: &str, t: &str) -> Res<()> {
        let v: serde_json::Value = serde_json::from_str(t)
            .map_err(|_| stream_err(format!("{url}: a text message that is not JSON")))?;
        match v.get("type").and_then(|t| t.as_str()) {
            Some("dropped") => {
                self.dropped += v.get("frames").and_then(|f| f.as_u64()).unwrap_or(0);
                Ok(())
            }
            Some("state") => {
                let state = v.get("state").and_then(|s| s.as_str()).unwrap_or_default();
                self.state = state.to_string();
                self.reason = v.get("reason").and_then(|r| r.as_str()).map(str::to_string);
                if state == "down" {
                    let why = format!(
                        "the stream is down: {}",
                        self.reason.as_deref().unwrap_or("no reason given")
                    );
                    return Err(self.end(url, why));
                }
                Ok(())
            }
            Some("error") => Err(stream_err(format!(
                "{url}: the server refused a message: {}",
                v.get("message")
                    .and_then(|m| m.as_str())
                    .unwrap_or_default()
            ))),
            _ => Err(stream_err(format!(
                "{url}: an unknown text message (expected dropped, state or error): {}",
                &t[..t.len().min(120)]
            ))),
        }
    }

    fn unit(&mut self, url: &str, b: &[u8]) -> Res<Step> {
        if b.len() < AU_HEADER || &b[..4] != b"FCAU" || b[4] != 1 {
            return Err(stream_err(format!(
                "{url}: a binary message that is not a version-1 fringecast access unit \
                 (expected the 24-byte FCAU header)"
            )));
        }
        let flags = b[5];
        let index = u64::from_le_bytes(b[8..16].try_into().map_err(input)?);
        let capture_us = u64::from_le_bytes(b[16..24].try_into().map_err(input)?);
        let payload = &b[AU_HEADER..];
        let index = match &mut self.video {
            Video::Png => {
                if flags & FLAG_PNG == 0 {
                    return Err(stream_err(format!("{url}: an H.264 unit on a png stream")));
                }
                let (h, img) = fringecast_codec::read(payload, &self.limits)
                    .map_err(|e| stream_err(format!("{url}: frame {index}: {e}")))?;
                if h.params != self.params {
                    return Err(stream_err(format!(
                        "{url}: frame {index} carries other codec parameters than the init \
                         message's"
                    )));
                }
                self.image = img;
                index
            }
            Video::H264(dec) => {
                if flags & FLAG_PNG != 0 {
                    return Err(stream_err(format!("{url}: a PNG unit on an h264 stream")));
                }
                if flags & FLAG_CONFIG != 0 {
                    // parameter sets only (no picture): every key frame carries them again,
                    // and the channel starts at a key frame
                    return Ok(Step::More);
                }
                let pts = i64::try_from(index)
                    .map_err(|_| stream_err(format!("{url}: frame index {index} out of range")))?;
                dec.send(payload, pts)
                    .map_err(|e| stream_err(format!("{url}: frame {index}: {e}")))?;
                match dec
                    .receive(&mut self.image)
                    .map_err(|e| stream_err(format!("{url}: frame {index}: {e}")))?
                {
                    Some(p) => p as u64,
                    None => return Ok(Step::More),
                }
            }
        };
        let stats = self
            .decoder
            .decode(&self.image, &mut self.frame)
            .map_err(|e| stream_err(format!("{url}: frame {index}: {e}")))?;
        self.index = Some(index);
        self.capture_us = Some(capture_us);
        Ok(Step::Frame(Owned::new(&self.frame, None, stats.valid)))
    }
}

#[pymethods]
impl Live {
    /// Connect to a stream of `fringecast serve`: `url` is `ws://HOST:PORT/ws/STREAM` (the
    /// `websocket` path of `GET /streams`); `token` the server's `--token` (sent as
    /// `Authorization: Bearer`); `timeout` (seconds, None: wait for ever) bounds the connection
    /// and each wait for the next frame.
    #[new]
    #[pyo3(signature = (url, *, token=None, timeout=10.0))]
    fn new(py: Python<'_>, url: &str, token: Option<&str>, timeout: Option<f64>) -> PyResult<Self> {
        let timeout = seconds("timeout", timeout)?;
        py.detach(|| connect(url, token, timeout))
    }

    /// The stream id (the init message's `stream`).
    #[getter]
    fn stream(&self) -> String {
        self.stream.clone()
    }

    /// Image size (width, height) of the frames.
    #[getter]
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// 3D frames per second the server sends.
    #[getter]
    fn fps(&self) -> f64 {
        self.fps
    }

    /// The video codec: "h264" or "png".
    #[getter]
    fn codec(&self) -> String {
        self.codec.clone()
    }

    /// The server's init message (JSON text).
    #[getter]
    fn init(&self) -> String {
        self.init.clone()
    }

    /// The calibration the stream carries.
    #[getter]
    fn calibration(&self) -> Calibration {
        Calibration {
            inner: self.calibration.clone(),
        }
    }

    /// The frame index (the server's) of the last frame returned; None before the first.
    #[getter]
    fn index(&self, py: Python<'_>) -> Option<u64> {
        py.detach(|| lock(&self.state).index)
    }

    /// Capture time of the last frame returned, µs since the Unix epoch (latency = now − it).
    #[getter]
    fn capture_time_us(&self, py: Python<'_>) -> Option<u64> {
        py.detach(|| lock(&self.state).capture_us)
    }

    /// Units the server dropped for this client because it fell behind (it then resumes at
    /// the next key frame).
    #[getter]
    fn dropped(&self, py: Python<'_>) -> u64 {
        py.detach(|| lock(&self.state).dropped)
    }

    /// The stream's state as last announced: "live", "stalled" or "down".
    #[getter]
    fn state(&self, py: Python<'_>) -> String {
        py.detach(|| lock(&self.state).state.clone())
    }

    /// Why the stream is stalled or down (None when live).
    #[getter]
    fn reason(&self, py: Python<'_>) -> Option<String> {
        py.detach(|| lock(&self.state).reason.clone())
    }

    /// True once close() was called.
    #[getter]
    fn closed(&self) -> bool {
        self.closed.load(Ordering::Relaxed)
    }

    /// Close the connection (also from another thread, under a waiting `next()`); iteration
    /// then stops.
    fn close(&self, py: Python<'_>) {
        self.closed.store(true, Ordering::Relaxed);
        if let Some(s) = lock(&self.socket).take() {
            let _ = s.shutdown(Shutdown::Both);
        }
        py.detach(|| {
            let mut st = lock(&self.state);
            if let Some(mut ws) = st.ws.take() {
                let _ = ws.close(None);
                let _ = ws.flush();
            }
        });
    }

    fn __enter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    #[pyo3(signature = (exc_type, exc, tb))]
    fn __exit__(
        &self,
        py: Python<'_>,
        exc_type: &Bound<'_, PyAny>,
        exc: &Bound<'_, PyAny>,
        tb: &Bound<'_, PyAny>,
    ) -> bool {
        let _ = (exc_type, exc, tb);
        self.close(py);
        false
    }

    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    /// The next frame, waiting at most `timeout` for it (fringecast.StreamTimeout, the stream
    /// goes on); StopIteration after close(); fringecast.StreamError when the stream ends.
    fn __next__(&self, py: Python<'_>) -> PyResult<Option<Frame>> {
        let deadline = self.timeout.map(|t| Instant::now() + t);
        let owned = py.detach(|| -> PyResult<Option<Owned>> {
            let mut st = lock(&self.state);
            loop {
                if self.closed.load(Ordering::Relaxed) {
                    return Ok(None);
                }
                if let Some(why) = &st.ended {
                    return Err(Error::Stream(why.clone()).into());
                }
                match st.step(&self.url) {
                    Ok(Step::Frame(o)) => return Ok(Some(o)),
                    Ok(Step::More) => {}
                    // a socket shut down by close() from another thread
                    Err(_) if self.closed.load(Ordering::Relaxed) => return Ok(None),
                    Err(e) => return Err(e.into()),
                }
                signals()?;
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    return Err(Error::Timeout(format!(
                        "{}: no frame within {:.3} s",
                        self.url,
                        self.timeout.unwrap_or_default().as_secs_f64()
                    ))
                    .into());
                }
            }
        })?;
        owned.map(|o| o.into_py(py)).transpose()
    }

    fn __repr__(&self) -> String {
        format!(
            "Live({:?}, {}x{}, {})",
            self.url, self.width, self.height, self.codec
        )
    }
}
