//! The projector window: a borderless fullscreen winit window on one X11 monitor, drawn with
//! softbuffer (a CPU copy of pre-converted images; no GPU). See `docs/projector.md`.
//!
//! winit allows one event loop per process, for the life of the process. So the event loop is a
//! process-wide service: it starts on its own thread with the first [`WindowProjector`], stays up
//! for later ones (open, drop, open again), and is driven over its proxy; every window and
//! softbuffer surface lives on that thread. [`shutdown_window_system`] ends it (for tests that
//! stop their X server).

use std::collections::HashMap;
use std::fmt;
use std::num::NonZeroU32;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use fringecast_core::PatternSet;
use winit::application::ApplicationHandler;
use winit::dpi::{PhysicalPosition, PhysicalSize};
use winit::event::{ElementState, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop, EventLoopProxy, OwnedDisplayHandle};
use winit::keyboard::{Key, NamedKey};
use winit::platform::x11::EventLoopBuilderExtX11;
use winit::raw_window_handle::{HasWindowHandle, RawWindowHandle};
use winit::window::{Fullscreen, Window, WindowId};
use x11rb::connection::Connection;
use x11rb::protocol::xproto::{ConnectionExt as _, MapState};
use x11rb::rust_connection::RustConnection;

use super::frames::{output_lut, Frames};
use super::monitor::{self, MonitorInfo};
use crate::config::{MonitorChoice, ProjectorKind};
use crate::{Presented, Projector, ProjectorConfig, RigError, Still};

/// How long the window may take to be mapped over its monitor (a window manager may take a
/// while to make it fullscreen).
const PLACE_TIMEOUT: Duration = Duration::from_secs(5);
/// How long one present may take before the window thread counts as stuck.
const PRESENT_TIMEOUT: Duration = Duration::from_secs(5);
/// How long the window thread may take to open the display.
const START_TIMEOUT: Duration = Duration::from_secs(20);

// ---------------------------------------------------------------------------------------------
// The window thread

enum Request {
    Open(Box<OpenRequest>),
    Show { id: u64, what: Still },
    Close { id: u64 },
    Shutdown,
}

struct OpenRequest {
    id: u64,
    frames: Frames,
    monitor: Option<MonitorChoice>,
    reply: mpsc::Sender<Result<Reply, RigError>>,
    quit: Arc<AtomicBool>,
}

enum Reply {
    Opened { xid: u32, monitor: MonitorInfo },
    Shown,
}

struct WinState {
    // Field order is drop order: the surface goes before its window.
    surface: softbuffer::Surface<OwnedDisplayHandle, Rc<Window>>,
    window: Rc<Window>,
    frames: Frames,
    current: Still,
    reply: mpsc::Sender<Result<Reply, RigError>>,
    quit: Arc<AtomicBool>,
}

#[derive(Default)]
struct App {
    context: Option<softbuffer::Context<OwnedDisplayHandle>>,
    by_window: HashMap<WindowId, u64>,
    states: HashMap<u64, WinState>,
}

fn sb_err(what: &str) -> impl FnOnce(softbuffer::SoftBufferError) -> RigError + '_ {
    move |e| RigError::Display(format!("{what}: {e}"))
}

impl App {
    fn open(&mut self, el: &ActiveEventLoop, req: OpenRequest) -> Result<Reply, RigError> {
        let handles: Vec<_> = el.available_monitors().collect();
        let infos: Vec<MonitorInfo> = handles
            .iter()
            .enumerate()
            .map(|(index, m)| MonitorInfo {
                index,
                name: m.name(),
                width: m.size().width,
                height: m.size().height,
                x: m.position().x,
                y: m.position().y,
                refresh_millihertz: m.refresh_rate_millihertz(),
            })
            .collect();
        let info = monitor::select(&infos, req.monitor.as_ref())?.clone();
        monitor::check_size(&info, req.frames.size())?;
        let (w, h) = req.frames.size();
        let (w32, h32) = (w as u32, h as u32);
        // Position and size are set as well as the fullscreen hint: without a window manager
        // (Xvfb, a bare X server for the projector) the hint does nothing.
        let attrs = Window::default_attributes()
            .with_title("fringecast projector")
            .with_decorations(false)
            .with_resizable(false)
            .with_inner_size(PhysicalSize::new(w32, h32))
            .with_position(PhysicalPosition::new(info.x, info.y))
            .with_fullscreen(Some(Fullscreen::Borderless(Some(
                handles[info.index].clone(),
            ))));
        let window = Rc::new(el.create_window(attrs).map_err(|e| {
            RigError::Display(format!(
                "cannot create the projector window on {}: {e}",
                info.describe()
            ))
        })?);
        window.set_cursor_visible(false);
        let xid = match window.window_handle().map(|h| h.as_raw()) {
            Ok(RawWindowHandle::Xlib(h)) => h.window as u32,
            Ok(RawWindowHandle::Xcb(h)) => h.window.get(),
            other => {
                return Err(RigError::Display(format!(
                    "the projector window is not an X11 window ({other:?})"
                )))
            }
        };
        if self.context.is_none() {
            self.context = Some(
                softbuffer::Context::new(el.owned_display_handle())
                    .map_err(sb_err("softbuffer cannot use the display"))?,
            );
        }
        let context = self
            .context
            .as_ref()
            .ok_or_else(|| RigError::Display("softbuffer has no display context".into()))?;
        let mut surface = softbuffer::Surface::new(context, window.clone())
            .map_err(sb_err("softbuffer cannot draw to the projector window"))?;
        let (Some(nw), Some(nh)) = (NonZeroU32::new(w32), NonZeroU32::new(h32)) else {
            return Err(RigError::Display(format!(
                "projector size {w}×{h} is empty"
            )));
        };
        surface
            .resize(nw, nh)
            .map_err(sb_err("softbuffer cannot size the projector window"))?;
        self.by_window.insert(window.id(), req.id);
        self.states.insert(
            req.id,
            WinState {
                surface,
                window,
                frames: req.frames,
                current: Still::Black,
                reply: req.reply,
                quit: req.quit,
            },
        );
        Ok(Reply::Opened { xid, monitor: info })
    }
}

impl WinState {
    /// Copy the image into the window's buffer, present it, and wait until the X server has
    /// processed it: softbuffer follows each shared-memory image with a `GetInputFocus` request
    /// on the same connection, and taking the buffer again waits for its reply.
    fn present(&mut self, what: Still) -> Result<(), RigError> {
        let px = self.frames.get(what)?;
        let mut buf = self
            .surface
            .buffer_mut()
            .map_err(sb_err("softbuffer buffer"))?;
        if buf.len() != px.len() {
            return Err(RigError::Display(format!(
                "softbuffer gave a buffer of {} pixels, expected {}",
                buf.len(),
                px.len()
            )));
        }
        buf.copy_from_slice(px);
        self.window.pre_present_notify();
        buf.present().map_err(sb_err("softbuffer present"))?;
        let _wait = self
            .surface
            .buffer_mut()
            .map_err(sb_err("softbuffer present (waiting for the X server)"))?;
        self.current = what;
        Ok(())
    }
}

impl ApplicationHandler<Request> for App {
    fn resumed(&mut self, _event_loop: &ActiveEventLoop) {}

    fn user_event(&mut self, el: &ActiveEventLoop, request: Request) {
        match request {
            Request::Open(req) => {
                let reply = req.reply.clone();
                let r = self.open(el, *req);
                let _ = reply.send(r);
            }
            Request::Show { id, what } => {
                if let Some(st) = self.states.get_mut(&id) {
                    let r = st.present(what).map(|()| Reply::Shown);
                    let _ = st.reply.send(r);
                }
            }
            Request::Close { id } => {
                if let Some(st) = self.states.remove(&id) {
                    self.by_window.remove(&st.window.id());
                }
            }
            Request::Shutdown => {
                self.states.clear();
                self.by_window.clear();
                self.context = None;
                el.exit();
            }
        }
    }

    fn window_event(&mut self, _el: &ActiveEventLoop, window: WindowId, event: WindowEvent) {
        let Some(st) = self
            .by_window
            .get(&window)
            .and_then(|id| self.states.get_mut(id))
        else {
            return;
        };
        match event {
            // Exposed again (mapped, uncovered): show the current image again.
            WindowEvent::RedrawRequested => {
                let current = st.current;
                if let Err(e) = st.present(current) {
                    tracing::warn!("projector window: redraw failed: {e}");
                }
            }
            WindowEvent::CloseRequested => st.quit.store(true, Ordering::Relaxed),
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => {
                let quit = match &event.logical_key {
                    Key::Named(NamedKey::Escape) => true,
                    Key::Character(c) => c.eq_ignore_ascii_case("q"),
                    _ => false,
                };
                if quit {
                    st.quit.store(true, Ordering::Relaxed);
                }
            }
            _ => {}
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The process-wide service

enum ServiceState {
    NotStarted,
    Running {
        proxy: EventLoopProxy<Request>,
        display: String,
        thread: JoinHandle<()>,
    },
    Failed(String),
    Shut,
}

static SERVICE: Mutex<ServiceState> = Mutex::new(ServiceState::NotStarted);
static NEXT_ID: AtomicU64 = AtomicU64::new(1);

fn service(display: &str) -> Result<EventLoopProxy<Request>, RigError> {
    let mut st = SERVICE.lock().unwrap_or_else(|p| p.into_inner());
    match &*st {
        ServiceState::Running {
            proxy, display: d, ..
        } => {
            return if d == display {
                Ok(proxy.clone())
            } else {
                Err(RigError::Display(format!(
                    "this process already drives X display {d}; it cannot open {display} as \
                     well (winit opens the window system once per process)"
                )))
            };
        }
        ServiceState::Failed(e) => {
            return Err(RigError::Display(format!(
                "the window system failed to start earlier in this process ({e}); winit \
                 cannot try again in the same process"
            )))
        }
        ServiceState::Shut => {
            return Err(RigError::Display(
                "the window system was shut down in this process (shutdown_window_system); \
                 winit cannot start it again"
                    .into(),
            ))
        }
        ServiceState::NotStarted => {}
    }
    // winit reads $DISPLAY; set it before its first use, while no window thread runs.
    if std::env::var("DISPLAY").ok().as_deref() != Some(display) {
        std::env::set_var("DISPLAY", display);
    }
    let (tx, rx) = mpsc::channel();
    let thread = std::thread::Builder::new()
        .name("fringecast-projector".into())
        .spawn(move || {
            let built = EventLoop::<Request>::with_user_event()
                .with_any_thread(true)
                .build();
            let event_loop = match built {
                Ok(el) => el,
                Err(e) => {
                    let _ = tx.send(Err(e.to_string()));
                    return;
                }
            };
            let _ = tx.send(Ok(event_loop.create_proxy()));
            let mut app = App::default();
            if let Err(e) = event_loop.run_app(&mut app) {
                tracing::error!("projector window thread: {e}");
            }
        })
        .map_err(|e| RigError::Display(format!("cannot start the window thread: {e}")))?;
    match rx.recv_timeout(START_TIMEOUT) {
        Ok(Ok(proxy)) => {
            *st = ServiceState::Running {
                proxy: proxy.clone(),
                display: display.to_string(),
                thread,
            };
            Ok(proxy)
        }
        Ok(Err(e)) => {
            *st = ServiceState::Failed(e.clone());
            Err(RigError::Display(format!(
                "cannot open X display {display} for the projector window: {e}"
            )))
        }
        Err(_) => {
            let e = format!("the window thread did not start within {START_TIMEOUT:?}");
            *st = ServiceState::Failed(e.clone());
            Err(RigError::Display(e))
        }
    }
}

/// End the window thread: every projector window closes, and this process cannot open one
/// again (winit runs one event loop per process). For a test that stops its X server: call it
/// first, so that no X connection is read after the server is gone (Xlib ends the process on a
/// lost connection).
pub fn shutdown_window_system() {
    let mut st = SERVICE.lock().unwrap_or_else(|p| p.into_inner());
    let old = std::mem::replace(&mut *st, ServiceState::Shut);
    match old {
        ServiceState::Running { proxy, thread, .. } => {
            if proxy.send_event(Request::Shutdown).is_ok() {
                let _ = thread.join();
            }
        }
        ServiceState::NotStarted => *st = ServiceState::NotStarted,
        other => *st = other,
    }
}

// ---------------------------------------------------------------------------------------------
// The projector

fn x_err(display: &str) -> impl Fn(&dyn fmt::Display) -> RigError + '_ {
    move |e| RigError::Display(format!("X display {display}: {e}"))
}

/// The X display the projector uses: `[projector] display`, else `$DISPLAY`.
pub fn display_name(cfg: &ProjectorConfig) -> Result<String, RigError> {
    cfg.display
        .clone()
        .or_else(|| std::env::var("DISPLAY").ok())
        .filter(|d| !d.is_empty())
        .ok_or_else(|| {
            RigError::Display(
                "no X display: set DISPLAY or the rig file's [projector] display (e.g. \":0\")"
                    .into(),
            )
        })
}

/// A pattern sequence shown in a borderless fullscreen window on one monitor of an X display
/// ([`Projector`]). See `docs/projector.md` for what "presented" means here.
pub struct WindowProjector {
    id: u64,
    display: String,
    proxy: EventLoopProxy<Request>,
    replies: mpsc::Receiver<Result<Reply, RigError>>,
    /// fringecast's own connection to the display: placement checks and the round trip after
    /// each present.
    conn: RustConnection,
    xid: u32,
    monitor: MonitorInfo,
    size: (usize, usize),
    patterns: usize,
    period: Duration,
    hold: u32,
    opened: Instant,
    last: Option<(Instant, u64)>,
    quit: Arc<AtomicBool>,
}

impl fmt::Debug for WindowProjector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("WindowProjector")
            .field("display", &self.display)
            .field("window", &format_args!("{:#x}", self.xid))
            .field("monitor", &self.monitor)
            .field("size", &self.size)
            .field("patterns", &self.patterns)
            .field("period", &self.period)
            .field("refreshes_per_pattern", &self.hold)
            .finish_non_exhaustive()
    }
}

impl WindowProjector {
    /// Open the window for `set` (rendered here, gamma pre-compensated and converted once) on
    /// the configured display and monitor. The monitor must have the pattern set's size (the
    /// calibration's projector size); anything else is refused with both sizes in the message.
    /// Returns once the window covers the monitor and shows black.
    pub fn open(cfg: &ProjectorConfig, set: &PatternSet) -> Result<Self, RigError> {
        if cfg.kind != ProjectorKind::Window {
            return Err(RigError::Config(format!(
                "[projector] kind is {:?}; the projector window needs kind = \"window\"",
                cfg.kind
            )));
        }
        if cfg.refreshes_per_pattern == 0 {
            return Err(RigError::Config(
                "[projector] refreshes_per_pattern is 0, expected 1 or more".into(),
            ));
        }
        let lut = output_lut(cfg.gamma, cfg.levels)?;
        let images = fringecast_phase::pattern::render_set(set)?;
        let size = (set.projector_width, set.projector_height);
        let frames = Frames::new(size.0, size.1, &images, &lut)?;
        let patterns = frames.pattern_count();

        let display = display_name(cfg)?;
        let (conn, screen) = x11rb::connect(Some(&display)).map_err(|e| {
            RigError::Display(format!(
                "cannot connect to X display {display}: {e} (is an X server running there?)"
            ))
        })?;
        let root = conn
            .setup()
            .roots
            .get(screen)
            .map(|s| s.root)
            .ok_or_else(|| {
                RigError::Display(format!("X display {display} has no screen {screen}"))
            })?;
        let proxy = service(&display)?;

        let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
        let (tx, replies) = mpsc::channel();
        let quit = Arc::new(AtomicBool::new(false));
        let req = OpenRequest {
            id,
            frames,
            monitor: cfg.monitor.clone(),
            reply: tx,
            quit: quit.clone(),
        };
        let closed = || RigError::Disconnected {
            device: format!("X display {display}"),
            detail: "the projector window thread has ended".into(),
        };
        proxy
            .send_event(Request::Open(Box::new(req)))
            .map_err(|_| closed())?;
        let (xid, monitor) = match replies.recv_timeout(START_TIMEOUT) {
            Ok(Ok(Reply::Opened { xid, monitor })) => (xid, monitor),
            Ok(Ok(Reply::Shown)) => {
                return Err(RigError::Display(
                    "the window thread answered a show to an open".into(),
                ))
            }
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(closed()),
        };
        let mut p = Self {
            id,
            display,
            proxy,
            replies,
            conn,
            xid,
            period: monitor.refresh_period(),
            monitor,
            size,
            patterns,
            hold: cfg.refreshes_per_pattern,
            opened: Instant::now(),
            last: None,
            quit,
        };
        // On error from here on, dropping `p` closes the window.
        p.wait_placed(root)?;
        p.show(Still::Black)?;
        tracing::info!(
            "projector window on {} of X display {} ({} patterns, {:.2} Hz, {} refresh(es) per \
             pattern{})",
            p.monitor.describe(),
            p.display,
            p.patterns,
            1.0 / p.period.as_secs_f64(),
            p.hold,
            cfg.gamma
                .map(|g| format!(", gamma {g} pre-compensated"))
                .unwrap_or_default()
        );
        Ok(p)
    }

    /// Wait until the window is mapped and covers its monitor exactly.
    fn wait_placed(&self, root: u32) -> Result<(), RigError> {
        let err = x_err(&self.display);
        let start = Instant::now();
        let (want_w, want_h) = (self.size.0 as u16, self.size.1 as u16);
        let want_at = (self.monitor.x as i16, self.monitor.y as i16);
        loop {
            let attrs = self
                .conn
                .get_window_attributes(self.xid)
                .map_err(|e| err(&e))?
                .reply()
                .map_err(|e| err(&e))?;
            let geom = self
                .conn
                .get_geometry(self.xid)
                .map_err(|e| err(&e))?
                .reply()
                .map_err(|e| err(&e))?;
            let at = self
                .conn
                .translate_coordinates(self.xid, root, 0, 0)
                .map_err(|e| err(&e))?
                .reply()
                .map_err(|e| err(&e))?;
            let viewable = attrs.map_state == MapState::VIEWABLE;
            let placed =
                (geom.width, geom.height) == (want_w, want_h) && (at.dst_x, at.dst_y) == want_at;
            if viewable && placed {
                return Ok(());
            }
            if start.elapsed() > PLACE_TIMEOUT {
                return Err(RigError::Display(format!(
                    "the projector window did not cover {} within {PLACE_TIMEOUT:?}: it is {} \
                     at {}×{}{:+}{:+} (a window manager that refuses fullscreen?)",
                    self.monitor.describe(),
                    if viewable { "mapped" } else { "not mapped" },
                    geom.width,
                    geom.height,
                    at.dst_x,
                    at.dst_y
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The monitor the window covers.
    pub fn monitor(&self) -> &MonitorInfo {
        &self.monitor
    }

    /// The X display (e.g. `:0`).
    pub fn display(&self) -> &str {
        &self.display
    }

    /// The X window id of the projector window.
    pub fn x_window(&self) -> u32 {
        self.xid
    }

    /// Whether someone asked the window to go: Escape or Q pressed on it, or it was closed.
    pub fn user_quit(&self) -> bool {
        self.quit.load(Ordering::Relaxed)
    }
}

impl Projector for WindowProjector {
    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn pattern_count(&self) -> usize {
        self.patterns
    }

    /// Present `what` no earlier than `refreshes_per_pattern` refresh periods after the
    /// previous present, and return once the X server has processed it (two round trips: one on
    /// softbuffer's connection, one on fringecast's). X11 gives softbuffer no vsync feedback,
    /// so `from_vsync` is `false` and `present_id` is the refresh index counted by the clock.
    fn show(&mut self, what: Still) -> Result<Presented, RigError> {
        if let Some((last, _)) = self.last {
            let earliest = last + self.period * self.hold;
            let now = Instant::now();
            if now < earliest {
                std::thread::sleep(earliest - now);
            }
        }
        let closed = || RigError::Disconnected {
            device: format!("X display {}", self.display),
            detail: "the projector window thread has ended".into(),
        };
        self.proxy
            .send_event(Request::Show { id: self.id, what })
            .map_err(|_| closed())?;
        match self.replies.recv_timeout(PRESENT_TIMEOUT) {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => return Err(e),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                return Err(RigError::Display(format!(
                    "the projector window did not present within {PRESENT_TIMEOUT:?}"
                )))
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => return Err(closed()),
        }
        let err = x_err(&self.display);
        self.conn
            .get_input_focus()
            .map_err(|e| err(&e))?
            .reply()
            .map_err(|e| err(&e))?;
        let at = Instant::now();
        let refresh = (at.duration_since(self.opened).as_secs_f64() / self.period.as_secs_f64())
            .floor() as u64;
        let present_id = match self.last {
            Some((_, prev)) => refresh.max(prev + u64::from(self.hold)),
            None => refresh,
        };
        self.last = Some((at, present_id));
        Ok(Presented {
            pattern: match what {
                Still::Pattern(k) => Some(k),
                Still::White | Still::Black => None,
            },
            at,
            from_vsync: false,
            present_id,
        })
    }

    fn refresh_period(&self) -> Duration {
        self.period
    }
}

impl Drop for WindowProjector {
    fn drop(&mut self) {
        let _ = self.proxy.send_event(Request::Close { id: self.id });
    }
}
