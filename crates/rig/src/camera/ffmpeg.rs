//! FFmpeg input devices through libavdevice (`docs/cameras.md`): V4L2 webcams
//! (`format = "v4l2"`, `url = "/dev/video0"`), X11 screen grabs (`format = "x11grab"`,
//! `url = ":99.0+0,0"`) and any other input format FFmpeg has, with `options` passed to it as
//! the input's options (`video_size`, `framerate`, `input_format`, …).
//!
//! Frames are decoded and converted to 8-bit grey by swscale into one reused frame, then
//! copied into the returned [`FrameData::U8`] plane. The device timestamp is the packet's
//! presentation time in ns (for x11grab and V4L2 with `ts = "abs"` that is wall-clock time);
//! the frame id counts the frames this camera decoded.
//!
//! These devices free-run: [`Camera::trigger`] only notes the time, and in
//! [`TriggerMode::Software`] [`Camera::next_frame`] skips every frame taken before the last
//! trigger, so software synchronisation (show, settle, trigger, receive) gets the first frame
//! exposed after the pattern settled. Frames are compared by their device timestamp when it
//! is wall-clock time (checked on the first frame: within 10 s of the host's clock), else by
//! the host time they arrived.
//!
//! `next_frame(timeout)` cannot hang: the input is opened non-blocking, and an interrupt
//! callback stops any FFmpeg call past the deadline. (x11grab sleeps inside FFmpeg until its
//! next frame time, so it may overrun the timeout by up to one frame period.)
#![allow(unsafe_code)]

use std::collections::BTreeMap;
use std::ffi::{c_int, c_void, CString};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use ff::ffi;
use ff::format::Pixel;
use ff::software::scaling;
use ffmpeg_next as ff;
use fringecast_core::Plane;

use crate::config::CameraConfig;
use crate::{Camera, CameraFrame, FrameData, RigError, TriggerMode};

/// How long opening a device may take (connecting, probing the first frames).
const OPEN_TIMEOUT: Duration = Duration::from_secs(10);

/// A deadline the interrupt callback reads: FFmpeg calls return `AVERROR_EXIT` after it.
#[derive(Debug)]
struct Deadline {
    base: Instant,
    /// ns after `base`; `u64::MAX`: none.
    at_ns: AtomicU64,
}

impl Deadline {
    fn set(&self, after: Duration) {
        let at = self.base.elapsed() + after;
        let ns = u64::try_from(at.as_nanos()).unwrap_or(u64::MAX - 1);
        self.at_ns.store(ns, Ordering::SeqCst);
    }
    fn clear(&self) {
        self.at_ns.store(u64::MAX, Ordering::SeqCst);
    }
    fn passed(&self) -> bool {
        let now = u64::try_from(self.base.elapsed().as_nanos()).unwrap_or(u64::MAX);
        now >= self.at_ns.load(Ordering::SeqCst)
    }
}

/// FFmpeg's interrupt callback: 1 (stop) once the deadline has passed.
unsafe extern "C" fn interrupt(opaque: *mut c_void) -> c_int {
    if opaque.is_null() {
        return 0;
    }
    // SAFETY: `opaque` is `Arc::as_ptr` of the Deadline that the `Open` holding this format
    // context keeps alive (the context is closed before the Arc is dropped).
    let deadline = unsafe { &*(opaque as *const Deadline) };
    c_int::from(deadline.passed())
}

/// A liveness check for an x11grab display. FFmpeg 5.1's x11grab does not notice that its X
/// server went away (it goes on returning black frames), so the camera checks with every frame
/// that the display still accepts connections (one local connect, a few µs).
#[derive(Debug)]
struct X11Probe {
    display: String,
    unix: Option<String>,
    tcp: Option<String>,
}

impl X11Probe {
    /// From an x11grab URL `[host]:N[.S][+x,y]` (empty: `$DISPLAY`).
    fn from_url(url: &str) -> Option<X11Probe> {
        let display = if url.is_empty() || url.starts_with('+') {
            std::env::var("DISPLAY").ok()?
        } else {
            url.split('+').next()?.to_string()
        };
        let (host, rest) = display.rsplit_once(':')?;
        let number: u32 = rest.split('.').next()?.parse().ok()?;
        let (unix, tcp) = if host.is_empty() || host == "unix" {
            (Some(format!("/tmp/.X11-unix/X{number}")), None)
        } else {
            (None, Some(format!("{host}:{}", 6000 + number)))
        };
        Some(X11Probe { display, unix, tcp })
    }

    /// `Err` with the reason when the X server no longer accepts connections.
    fn check(&self) -> Result<(), String> {
        if let Some(path) = &self.unix {
            let file = std::os::unix::net::UnixStream::connect(path);
            if file.is_ok() {
                return Ok(());
            }
            // Linux X servers also listen on the abstract socket of the same name.
            #[cfg(target_os = "linux")]
            {
                use std::os::linux::net::SocketAddrExt;
                if let Ok(addr) = std::os::unix::net::SocketAddr::from_abstract_name(path) {
                    if std::os::unix::net::UnixStream::connect_addr(&addr).is_ok() {
                        return Ok(());
                    }
                }
            }
            return Err(format!(
                "the X server of display {} does not accept connections any more ({})",
                self.display,
                file.err().map(|e| e.to_string()).unwrap_or_default()
            ));
        }
        if let Some(addr) = &self.tcp {
            use std::net::ToSocketAddrs;
            let ok = addr
                .to_socket_addrs()
                .ok()
                .and_then(|mut a| a.next())
                .is_some_and(|a| {
                    std::net::TcpStream::connect_timeout(&a, Duration::from_millis(500)).is_ok()
                });
            if !ok {
                return Err(format!(
                    "the X server of display {} does not accept connections any more",
                    self.display
                ));
            }
        }
        Ok(())
    }
}

/// The swscale context, owned by one camera.
struct Scaler(scaling::Context);
// SAFETY: an SwsContext has no thread affinity; it is only used through `&mut` by the one
// camera that owns it, so moving it to another thread is sound.
unsafe impl Send for Scaler {}

/// What is open while the device is.
struct Open {
    // Field order = drop order: the input (whose callback reads `deadline`) goes first.
    input: ff::format::context::Input,
    decoder: ff::decoder::Video,
    scaler: Option<(Pixel, u32, u32, Scaler)>,
    decoded: ff::frame::Video,
    gray: ff::frame::Video,
    packet: ff::Packet,
    stream: usize,
    time_base: ff::Rational,
    _deadline: Arc<Deadline>,
}

/// An FFmpeg input device as a camera. See the module documentation.
pub struct FfmpegCamera {
    format: String,
    url: String,
    options: BTreeMap<String, String>,
    trigger_mode: TriggerMode,
    name: String,
    open: Option<Open>,
    deadline: Arc<Deadline>,
    size: (usize, usize),
    running: bool,
    frame_id: u64,
    /// `Some(true)` when device timestamps are wall-clock ns (decided on the first frame).
    wall_clock: Option<bool>,
    /// The last software trigger: host time and wall-clock ns.
    triggered: Option<(Instant, u64)>,
    /// Frames skipped because they were taken before a trigger.
    skipped: u64,
    /// x11grab only: is the X server still there?
    x11: Option<X11Probe>,
}

impl std::fmt::Debug for FfmpegCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FfmpegCamera")
            .field("name", &self.name)
            .field("options", &self.options)
            .field("size", &self.size)
            .field("trigger", &self.trigger_mode)
            .field("open", &self.open.is_some())
            .field("frame_id", &self.frame_id)
            .finish()
    }
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

fn to_ns(ts: i64, tb: ff::Rational) -> u64 {
    if tb.denominator() == 0 {
        return 0;
    }
    let ns =
        i128::from(ts) * i128::from(tb.numerator()) * 1_000_000_000 / i128::from(tb.denominator());
    u64::try_from(ns.max(0)).unwrap_or(u64::MAX)
}

impl FfmpegCamera {
    /// Open the device `config.format` / `config.url` names with `config.options`; frames
    /// flow after [`Camera::start`].
    pub fn open(config: &CameraConfig) -> Result<Self, RigError> {
        let format = config
            .format
            .clone()
            .filter(|s| !s.is_empty())
            .ok_or_else(|| {
                RigError::Config(
                    "ffmpeg camera: `format` is required (e.g. \"v4l2\", \"x11grab\")".into(),
                )
            })?;
        let url = config
            .url
            .clone()
            .filter(|s| !s.is_empty())
            .ok_or_else(|| {
                RigError::Config(format!(
                "ffmpeg camera ({format}): `url` is required (e.g. \"/dev/video0\", \":99.0+0,0\")"
            ))
            })?;
        if config.trigger == TriggerMode::Hardware {
            return Err(RigError::Config(format!(
                "{format} {url}: FFmpeg input devices free-run; trigger = \"hardware\" needs a \
                 GenICam camera (kind = \"aravis\")"
            )));
        }
        let mut cam = FfmpegCamera {
            name: format!("{format} {url}"),
            format,
            url,
            options: config.options.clone(),
            trigger_mode: config.trigger,
            open: None,
            deadline: Arc::new(Deadline {
                base: Instant::now(),
                at_ns: AtomicU64::new(u64::MAX),
            }),
            size: (0, 0),
            running: false,
            frame_id: 0,
            wall_clock: None,
            triggered: None,
            skipped: 0,
            x11: None,
        };
        if cam.format == "x11grab" {
            cam.x11 = X11Probe::from_url(&cam.url);
        }
        cam.connect()?;
        Ok(cam)
    }

    /// Frames skipped (taken before a software trigger) since start.
    pub fn skipped_frames(&self) -> u64 {
        self.skipped
    }

    /// Whether device timestamps are wall-clock time (known after the first frame).
    pub fn timestamps_are_wall_clock(&self) -> Option<bool> {
        self.wall_clock
    }

    fn connect(&mut self) -> Result<(), RigError> {
        self.open = None;
        ff::init().map_err(|e| RigError::Config(format!("{}: FFmpeg init: {e}", self.name)))?;
        ff::device::register_all();
        self.deadline.set(OPEN_TIMEOUT);
        let input = self.open_input();
        self.deadline.clear();
        let input = input?;
        let (stream, time_base, params) = {
            let s = input
                .streams()
                .best(ff::media::Type::Video)
                .ok_or_else(|| RigError::Unexpected {
                    device: self.name.clone(),
                    detail: "no video stream (expected a video input device)".into(),
                })?;
            (s.index(), s.time_base(), s.parameters())
        };
        let decoder = ff::codec::context::Context::from_parameters(params)
            .and_then(|c| c.decoder().video())
            .map_err(|e| RigError::Unexpected {
                device: self.name.clone(),
                detail: format!("cannot decode its video stream: {e}"),
            })?;
        let (w, h) = (decoder.width(), decoder.height());
        if w == 0 || h == 0 {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!("reports a {w}x{h} video (expected a frame size)"),
            });
        }
        self.size = (w as usize, h as usize);
        tracing::info!(camera = %self.name, width = w, height = h, "ffmpeg camera opened");
        self.open = Some(Open {
            input,
            decoder,
            scaler: None,
            decoded: ff::frame::Video::empty(),
            gray: ff::frame::Video::new(Pixel::GRAY8, w, h),
            packet: ff::Packet::empty(),
            stream,
            time_base,
            _deadline: self.deadline.clone(),
        });
        Ok(())
    }

    /// `avformat_open_input` with our interrupt callback, non-blocking, and the options; the
    /// options FFmpeg did not take are an error.
    fn open_input(&self) -> Result<ff::format::context::Input, RigError> {
        let cstr = |s: &str, what: &str| {
            CString::new(s)
                .map_err(|_| RigError::Config(format!("{}: {what} contains a NUL byte", self.name)))
        };
        let fmt_c = cstr(&self.format, "format")?;
        let url_c = cstr(&self.url, "url")?;
        let mut dict = ff::Dictionary::new();
        for (k, v) in &self.options {
            dict.set(k, v);
        }
        // SAFETY: plain FFmpeg C calls; every pointer passed is valid for the call (the C
        // strings live to the end of this function, the deadline as long as the context, see
        // `Open`); the context is either closed here on failure or handed to `Input::wrap`,
        // which owns it from then on.
        unsafe {
            let ifmt = ffi::av_find_input_format(fmt_c.as_ptr());
            if ifmt.is_null() {
                return Err(RigError::Config(format!(
                    "{}: FFmpeg has no input format '{}' (libavdevice devices: v4l2, x11grab, \
                     …; `ffmpeg -devices` lists them)",
                    self.name, self.format
                )));
            }
            let mut ctx = ffi::avformat_alloc_context();
            if ctx.is_null() {
                return Err(RigError::Config(format!("{}: out of memory", self.name)));
            }
            (*ctx).interrupt_callback = ffi::AVIOInterruptCB {
                callback: Some(interrupt),
                opaque: Arc::as_ptr(&self.deadline) as *mut c_void,
            };
            (*ctx).flags |= ffi::AVFMT_FLAG_NONBLOCK as c_int;
            let mut opts = dict.disown();
            let r = ffi::avformat_open_input(&mut ctx, url_c.as_ptr(), ifmt as _, &mut opts);
            let left = ff::Dictionary::own(opts);
            let unused: Vec<String> = left.iter().map(|(k, _)| k.to_string()).collect();
            if r < 0 {
                // avformat_open_input freed the context.
                let e = ff::Error::from(r);
                let detail = match e {
                    ff::Error::Exit => {
                        format!("did not open within {} s", OPEN_TIMEOUT.as_secs())
                    }
                    e => format!("cannot open: {e}"),
                };
                return Err(if r == ff::ffi::AVERROR(ff::util::error::EINVAL) {
                    RigError::Config(format!("{}: {detail} (check the options)", self.name))
                } else {
                    RigError::NotFound {
                        device: self.name.clone(),
                        detail,
                    }
                });
            }
            let input = ff::format::context::Input::wrap(ctx);
            if !unused.is_empty() {
                return Err(RigError::Config(format!(
                    "{}: options not known to {}: {}",
                    self.name,
                    self.format,
                    unused.join(", ")
                )));
            }
            let r = ffi::avformat_find_stream_info(ctx, std::ptr::null_mut());
            if r < 0 {
                return Err(RigError::NotFound {
                    device: self.name.clone(),
                    detail: format!("opened, but no stream found: {}", ff::Error::from(r)),
                });
            }
            Ok(input)
        }
    }

    fn disconnected(&mut self, detail: String) -> RigError {
        self.open = None;
        self.running = false;
        RigError::Disconnected {
            device: self.name.clone(),
            detail,
        }
    }

    fn timeout_error(&self, timeout: Duration) -> RigError {
        RigError::Timeout {
            device: self.name.clone(),
            waited_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
        }
    }

    /// Convert the decoded frame to grey and wrap it as a camera frame.
    fn convert(&mut self, received: Instant) -> Result<CameraFrame, RigError> {
        let name = self.name.clone();
        let (w, h) = self.size;
        let open = self.open.as_mut().ok_or_else(|| RigError::Disconnected {
            device: name.clone(),
            detail: "closed".into(),
        })?;
        let (fmt, fw, fh) = (
            open.decoded.format(),
            open.decoded.width(),
            open.decoded.height(),
        );
        if (fw as usize, fh as usize) != (w, h) {
            return Err(RigError::Unexpected {
                device: name,
                detail: format!("delivered a {fw}x{fh} frame (expected {w}x{h})"),
            });
        }
        let fresh = match &open.scaler {
            Some((f, sw, sh, _)) => (*f, *sw, *sh) != (fmt, fw, fh),
            None => true,
        };
        if fresh {
            let ctx =
                scaling::Context::get(fmt, fw, fh, Pixel::GRAY8, fw, fh, scaling::Flags::POINT)
                    .map_err(|e| RigError::Unexpected {
                        device: name.clone(),
                        detail: format!(
                            "delivered {fmt:?} frames, which swscale cannot turn into GRAY8 ({e})"
                        ),
                    })?;
            open.scaler = Some((fmt, fw, fh, Scaler(ctx)));
        }
        let Some((_, _, _, scaler)) = open.scaler.as_mut() else {
            return Err(RigError::Unexpected {
                device: name,
                detail: "no converter".into(),
            });
        };
        scaler
            .0
            .run(&open.decoded, &mut open.gray)
            .map_err(|e| RigError::Unexpected {
                device: name.clone(),
                detail: format!("grey conversion failed: {e}"),
            })?;
        let stride = open.gray.stride(0);
        let src = open.gray.data(0);
        let mut out = Vec::with_capacity(w * h);
        for y in 0..h {
            out.extend_from_slice(&src[y * stride..y * stride + w]);
        }
        let ts = open.decoded.timestamp().or(open.decoded.pts());
        let device_timestamp_ns = match ts {
            Some(t) => to_ns(t, open.time_base),
            None => wall_ns(),
        };
        let plane = Plane::from_vec(w, h, out)?;
        self.frame_id += 1;
        Ok(CameraFrame {
            data: FrameData::U8(plane),
            device_timestamp_ns,
            frame_id: self.frame_id,
            received,
        })
    }

    /// Whether a frame was taken before the last software trigger (and so is skipped).
    fn before_trigger(&mut self, frame: &CameraFrame) -> bool {
        if self.trigger_mode != TriggerMode::Software {
            return false;
        }
        let Some((at, at_wall)) = self.triggered else {
            return false;
        };
        let wall = *self.wall_clock.get_or_insert_with(|| {
            let now = wall_ns();
            now.abs_diff(frame.device_timestamp_ns) < 10_000_000_000
        });
        if wall {
            frame.device_timestamp_ns < at_wall
        } else {
            frame.received < at
        }
    }
}

impl Camera for FfmpegCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn start(&mut self) -> Result<(), RigError> {
        if self.open.is_none() {
            return Err(RigError::Disconnected {
                device: self.name.clone(),
                detail: "the device was lost earlier; reopen() it".into(),
            });
        }
        self.running = true;
        self.skipped = 0;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), RigError> {
        self.running = false;
        Ok(())
    }

    fn trigger(&mut self) -> Result<(), RigError> {
        if self.trigger_mode != TriggerMode::Software {
            return Err(RigError::Config(format!(
                "{}: trigger() needs trigger = \"software\" (this camera is {:?})",
                self.name, self.trigger_mode
            )));
        }
        self.triggered = Some((Instant::now(), wall_ns()));
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<CameraFrame, RigError> {
        if self.open.is_none() {
            return Err(RigError::Disconnected {
                device: self.name.clone(),
                detail: "the device was lost earlier; reopen() it".into(),
            });
        }
        if !self.running {
            return Err(RigError::Config(format!(
                "{}: next_frame() before start()",
                self.name
            )));
        }
        let started = Instant::now();
        self.deadline.set(timeout);
        let result = loop {
            let Some(open) = self.open.as_mut() else {
                break Err(RigError::Disconnected {
                    device: self.name.clone(),
                    detail: "closed".into(),
                });
            };
            match open.decoder.receive_frame(&mut open.decoded) {
                Ok(()) => {
                    let frame = match self.convert(Instant::now()) {
                        Ok(f) => f,
                        Err(e) => break Err(e),
                    };
                    if let Some(Err(gone)) = self.x11.as_ref().map(X11Probe::check) {
                        break Err(self.disconnected(gone));
                    }
                    if self.before_trigger(&frame) {
                        self.skipped += 1;
                        continue;
                    }
                    break Ok(frame);
                }
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {}
                Err(ff::Error::Eof) => {
                    break Err(self.disconnected("the decoder reached the end of the stream".into()))
                }
                Err(e) => {
                    break Err(RigError::Unexpected {
                        device: self.name.clone(),
                        detail: format!("cannot decode a frame: {e}"),
                    })
                }
            }
            let Some(open) = self.open.as_mut() else {
                continue;
            };
            match open.packet.read(&mut open.input) {
                Ok(()) => {
                    if open.packet.stream() == open.stream {
                        if let Err(e) = open.decoder.send_packet(&open.packet) {
                            break Err(RigError::Unexpected {
                                device: self.name.clone(),
                                detail: format!("cannot decode a packet: {e}"),
                            });
                        }
                    }
                }
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {
                    if self.deadline.passed() {
                        break Err(self.timeout_error(timeout));
                    }
                    let left = timeout.saturating_sub(started.elapsed());
                    std::thread::sleep(left.min(Duration::from_millis(1)));
                }
                Err(ff::Error::Exit) => break Err(self.timeout_error(timeout)),
                Err(ff::Error::Eof) => {
                    break Err(self.disconnected("the input ended (end of stream)".into()))
                }
                Err(e) => break Err(self.disconnected(format!("reading failed: {e}"))),
            }
            if self.deadline.passed() {
                break Err(self.timeout_error(timeout));
            }
        };
        self.deadline.clear();
        result
    }

    fn lost_frames(&self) -> u64 {
        // FFmpeg input devices do not report drops (V4L2 drops silently when its queue is
        // full); see docs/cameras.md.
        0
    }

    fn reopen(&mut self) -> Result<(), RigError> {
        self.open = None;
        self.running = false;
        self.wall_clock = None;
        let size = self.size;
        self.connect()?;
        if self.size != size {
            let now = self.size;
            self.size = size;
            self.open = None;
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!(
                    "came back with {}x{} frames (expected {}x{}, as before)",
                    now.0, now.1, size.0, size.1
                ),
            });
        }
        self.start()
    }
}
