//! GenICam cameras (GigE Vision, USB3 Vision) through Aravis 0.8 (`docs/cameras.md`).
//!
//! [`AravisCamera::open`] finds the camera by id (or takes the first one found), sets the
//! pixel format, ROI, exposure, gain and trigger from a [`CameraConfig`], and creates a stream
//! with a pool of `buffers` buffers. Frames keep the device's timestamp and GenICam block id;
//! lost frames are counted from the stream's statistics and from gaps in the block ids.
//!
//! Loopback GigE Vision (the `arv-fake-gv-camera-0.8` test camera on `127.0.0.1`) needs the
//! stream's packet socket off: Aravis would otherwise capture the stream with an `AF_PACKET`
//! socket that sees nothing on `lo`. It is turned off for a camera whose address is a loopback
//! address, and for any camera with `options.packet_socket = "off"`.
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ::aravis::glib;
use ::aravis::prelude::*;
use ::aravis::{
    Auto, Buffer, BufferPayloadType, BufferStatus, Camera as ArvCamera, DeviceError,
    GvStreamOption, PixelFormat, Stream,
};
use fringecast_core::Plane;

use crate::config::CameraConfig;
use crate::{Camera, CameraFrame, FrameData, RigError, TriggerMode};

/// Aravis' device list is global state; opening a camera updates it. One thread at a time.
static DEVICE_LIST: Mutex<()> = Mutex::new(());

/// The sample layout of a pixel format fringecast reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Samples {
    /// One byte per pixel: Mono8 and the 8-bit Bayer formats (left raw).
    U8,
    /// Two little-endian bytes per pixel, unpacked: Mono10/12/14/16 and 10/12/16-bit Bayer.
    U16,
}

/// The pixel formats fringecast reads, by GenICam name.
const FORMATS: &[(&str, PixelFormat, Samples)] = &[
    ("Mono8", PixelFormat::MONO_8, Samples::U8),
    ("Mono10", PixelFormat::MONO_10, Samples::U16),
    ("Mono12", PixelFormat::MONO_12, Samples::U16),
    ("Mono14", PixelFormat::MONO_14, Samples::U16),
    ("Mono16", PixelFormat::MONO_16, Samples::U16),
    ("BayerGR8", PixelFormat::BAYER_GR_8, Samples::U8),
    ("BayerRG8", PixelFormat::BAYER_RG_8, Samples::U8),
    ("BayerGB8", PixelFormat::BAYER_GB_8, Samples::U8),
    ("BayerBG8", PixelFormat::BAYER_BG_8, Samples::U8),
    ("BayerGR12", PixelFormat::BAYER_GR_12, Samples::U16),
    ("BayerRG12", PixelFormat::BAYER_RG_12, Samples::U16),
    ("BayerGB12", PixelFormat::BAYER_GB_12, Samples::U16),
    ("BayerBG12", PixelFormat::BAYER_BG_12, Samples::U16),
    ("BayerGR16", PixelFormat::BAYER_GR_16, Samples::U16),
    ("BayerRG16", PixelFormat::BAYER_RG_16, Samples::U16),
    ("BayerGB16", PixelFormat::BAYER_GB_16, Samples::U16),
    ("BayerBG16", PixelFormat::BAYER_BG_16, Samples::U16),
];

/// The sample layout of a GenICam pixel format name, or `None` for a format fringecast does
/// not read (packed, colour, YUV, …).
pub fn samples_of_name(name: &str) -> Option<(PixelFormat, Samples)> {
    FORMATS
        .iter()
        .find(|(n, _, _)| n.eq_ignore_ascii_case(name))
        .map(|&(_, f, s)| (f, s))
}

/// The GenICam name of a pixel format (its hexadecimal PFNC code when fringecast does not know
/// it).
pub fn format_name(format: PixelFormat) -> String {
    match FORMATS.iter().find(|(_, f, _)| *f == format) {
        Some((n, _, _)) => (*n).to_string(),
        None => match format {
            PixelFormat::RGB_8_PACKED => "RGB8".into(),
            PixelFormat::BGR_8_PACKED => "BGR8".into(),
            PixelFormat::YUV_422_PACKED => "YUV422_8_UYVY".into(),
            PixelFormat::MONO_12_PACKED => "Mono12Packed".into(),
            f => format!("pixel format 0x{:08x}", f.raw()),
        },
    }
}

/// What fringecast reads, for error messages.
fn readable_formats() -> String {
    FORMATS
        .iter()
        .map(|(n, _, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Frames lost between two GenICam block ids. GigE Vision 1.x block ids are 16 bits and skip
/// 0 when they wrap (…, 65535, 1, 2, …); a smaller id that is not a wrap means the camera
/// restarted its counter, which loses nothing we can count.
pub fn frames_between(previous: u64, id: u64) -> u64 {
    if id > previous {
        id - previous - 1
    } else if (0xFF00..=0xFFFF).contains(&previous) && (1..0x100).contains(&id) {
        (0xFFFF - previous) + (id - 1)
    } else {
        0
    }
}

/// The state while a device is open.
struct Open {
    camera: ArvCamera,
    stream: Stream,
    /// Set by the device's `control-lost` signal (GigE heartbeat failed).
    control_lost: Arc<AtomicBool>,
    /// The stream statistics when acquisition started (they count from stream creation).
    stats_base: u64,
}

/// A GenICam camera through Aravis. See the module documentation.
pub struct AravisCamera {
    config: CameraConfig,
    /// The id it was asked for (`None`: the first camera), used to reopen.
    wanted: Option<String>,
    /// "vendor model (device id)" once opened; the asked-for id before.
    name: String,
    open: Option<Open>,
    format: PixelFormat,
    samples: Samples,
    size: (usize, usize),
    acquiring: bool,
    last_frame_id: Option<u64>,
    /// Lost frames seen as block-id gaps since start.
    gap_lost: u64,
    /// Lost frames counted before the last reopen (since start).
    lost_before: u64,
}

impl std::fmt::Debug for AravisCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AravisCamera")
            .field("name", &self.name)
            .field("format", &format_name(self.format))
            .field("size", &self.size)
            .field("trigger", &self.config.trigger)
            .field("open", &self.open.is_some())
            .field("acquiring", &self.acquiring)
            .finish()
    }
}

fn describe(e: &glib::Error) -> String {
    e.message().to_string()
}

fn is_gone(e: &glib::Error) -> bool {
    matches!(
        e.kind::<DeviceError>(),
        Some(
            DeviceError::Timeout
                | DeviceError::NotConnected
                | DeviceError::TransferError
                | DeviceError::NotFound
        )
    )
}

/// The cameras Aravis finds now, as "id (vendor model, address)" lines.
fn discovered() -> Vec<(String, String)> {
    let _lock = DEVICE_LIST.lock().unwrap_or_else(|p| p.into_inner());
    // SAFETY: Aravis' device list is only touched while DEVICE_LIST is held.
    let list = unsafe { ::aravis::get_device_list() };
    list.into_iter()
        .map(|d| {
            let id = d.id.to_string_lossy().into_owned();
            let about = format!(
                "{} {}, {} {}",
                d.vendor.to_string_lossy(),
                d.model.to_string_lossy(),
                d.protocol.to_string_lossy(),
                d.address.to_string_lossy()
            );
            (id, about)
        })
        .collect()
}

fn discovered_text() -> String {
    let found = discovered();
    if found.is_empty() {
        "Aravis found no camera (GigE Vision: same subnet, no firewall on UDP 3956; USB3 \
         Vision: udev rules and permissions)"
            .into()
    } else {
        let list: Vec<String> = found.iter().map(|(id, a)| format!("{id} ({a})")).collect();
        format!("cameras found: {}", list.join("; "))
    }
}

/// Whether the camera opened for `wanted` (an id, an address, or `None`: the first found) has
/// a loopback address.
fn is_loopback_address(wanted: Option<&str>) -> bool {
    let parse = |s: &str| {
        s.parse::<std::net::IpAddr>()
            .map(|a| a.is_loopback())
            .unwrap_or(false)
    };
    if wanted.is_some_and(parse) {
        return true;
    }
    let found = discovered();
    let entry = match wanted {
        Some(w) => found.iter().find(|(id, _)| id == w),
        None => found.first(),
    };
    entry.is_some_and(|(_, about)| about.rsplit(' ').next().is_some_and(parse))
}

impl AravisCamera {
    /// Open the camera `config.id` names (the first camera found when it names none) and
    /// configure it; acquisition starts with [`Camera::start`].
    pub fn open(config: &CameraConfig) -> Result<Self, RigError> {
        let wanted = config.id.clone().filter(|s| !s.is_empty());
        let requested = config.pixel_format.as_deref().unwrap_or("Mono8");
        let name = match &wanted {
            Some(id) => format!("aravis camera '{id}'"),
            None => "aravis camera (first found)".to_string(),
        };
        let Some((format, samples)) = samples_of_name(requested) else {
            return Err(RigError::Config(format!(
                "{name}: pixel format '{requested}' is not one fringecast reads (expected one \
                 of {})",
                readable_formats()
            )));
        };
        if config.buffers == 0 {
            return Err(RigError::Config(format!(
                "{name}: buffers = 0 (expected at least 1 stream buffer)"
            )));
        }
        if config.trigger == TriggerMode::Hardware && config.trigger_line.is_none() {
            return Err(RigError::Config(format!(
                "{name}: trigger = \"hardware\" needs trigger_line (e.g. \"Line0\")"
            )));
        }
        let mut cam = AravisCamera {
            config: config.clone(),
            wanted,
            name,
            open: None,
            format,
            samples,
            size: (0, 0),
            acquiring: false,
            last_frame_id: None,
            gap_lost: 0,
            lost_before: 0,
        };
        cam.connect()?;
        Ok(cam)
    }

    /// The pixel format frames arrive in.
    pub fn pixel_format(&self) -> String {
        format_name(self.format)
    }

    /// The device's serial number (GenICam `DeviceID`, e.g. `GV01` for `Aravis-Fake-GV01`).
    pub fn serial(&self) -> Option<String> {
        let open = self.open.as_ref()?;
        open.camera.device_id().ok().map(|s| s.to_string())
    }

    fn config_error(&self, what: &str, e: &glib::Error) -> RigError {
        RigError::Config(format!("{}: {what}: {}", self.name, describe(e)))
    }

    /// Find, open and configure the device; create the stream and its buffers.
    fn connect(&mut self) -> Result<(), RigError> {
        self.open = None;
        let camera = {
            let _lock = DEVICE_LIST.lock().unwrap_or_else(|p| p.into_inner());
            ArvCamera::new(self.wanted.as_deref())
        };
        let camera = match camera {
            Ok(c) => c,
            Err(e) => {
                let detail = format!("{}; {}", describe(&e), discovered_text());
                return Err(RigError::NotFound {
                    device: self.name.clone(),
                    detail,
                });
            }
        };
        let vendor = camera
            .vendor_name()
            .map(|s| s.to_string())
            .unwrap_or_default();
        let model = camera
            .model_name()
            .map(|s| s.to_string())
            .unwrap_or_default();
        let serial = camera
            .device_id()
            .map(|s| s.to_string())
            .unwrap_or_default();
        self.name = match &self.wanted {
            Some(w) if *w == serial => format!("{vendor} {model} ({w})"),
            Some(w) => format!("{vendor} {model} ({w}, serial {serial})"),
            None => format!("{vendor} {model} (serial {serial})"),
        };

        // Pixel format: one the camera offers, read back.
        let wanted = format_name(self.format);
        let offered: Vec<String> = camera
            .dup_available_pixel_formats_as_strings()
            .map(|v| v.iter().map(|s| s.to_string()).collect())
            .unwrap_or_default();
        if !offered.is_empty() && !offered.iter().any(|o| o.eq_ignore_ascii_case(&wanted)) {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!(
                    "pixel format {wanted} asked for, but the camera offers only {}",
                    offered.join(", ")
                ),
            });
        }
        camera
            .set_pixel_format(self.format)
            .map_err(|e| self.config_error(&format!("setting PixelFormat = {wanted}"), &e))?;
        let now = camera
            .pixel_format()
            .map_err(|e| self.config_error("reading PixelFormat", &e))?;
        if now != self.format {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!(
                    "PixelFormat reads {} after setting it to {wanted}",
                    format_name(now)
                ),
            });
        }

        // ROI.
        if let Some([x, y, w, h]) = self.config.roi {
            let as_i32 = |v: u32| i32::try_from(v).unwrap_or(i32::MAX);
            if let Err(e) = camera.set_region(as_i32(x), as_i32(y), as_i32(w), as_i32(h)) {
                let sensor = camera.sensor_size().unwrap_or((0, 0));
                return Err(RigError::Config(format!(
                    "{}: roi [{x}, {y}, {w}, {h}] not accepted ({}); the sensor is {}x{}",
                    self.name,
                    describe(&e),
                    sensor.0,
                    sensor.1
                )));
            }
        }
        let (_, _, w, h) = camera
            .region()
            .map_err(|e| self.config_error("reading the region (Width, Height)", &e))?;
        if w <= 0 || h <= 0 {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!("the camera reports a {w}x{h} image"),
            });
        }
        self.size = (w as usize, h as usize);

        // Exposure and gain, manual.
        if let Some(us) = self.config.exposure_us {
            if camera.is_exposure_auto_available().unwrap_or(false) {
                camera
                    .set_exposure_time_auto(Auto::Off)
                    .map_err(|e| self.config_error("setting ExposureAuto = Off", &e))?;
            }
            if let Err(e) = camera.set_exposure_time(us) {
                let (lo, hi) = camera
                    .exposure_time_bounds()
                    .unwrap_or((f64::NAN, f64::NAN));
                return Err(RigError::Config(format!(
                    "{}: exposure_us = {us} not accepted ({}); the camera takes {lo}..{hi} µs",
                    self.name,
                    describe(&e)
                )));
            }
        }
        if let Some(db) = self.config.gain_db {
            if camera.is_gain_auto_available().unwrap_or(false) {
                camera
                    .set_gain_auto(Auto::Off)
                    .map_err(|e| self.config_error("setting GainAuto = Off", &e))?;
            }
            if let Err(e) = camera.set_gain(db) {
                let (lo, hi) = camera.gain_bounds().unwrap_or((f64::NAN, f64::NAN));
                return Err(RigError::Config(format!(
                    "{}: gain_db = {db} not accepted ({}); the camera takes {lo}..{hi} dB",
                    self.name,
                    describe(&e)
                )));
            }
        }

        // Trigger.
        match self.config.trigger {
            TriggerMode::Software => camera
                .set_trigger("Software")
                .map_err(|e| self.config_error("setting a software trigger", &e))?,
            TriggerMode::Hardware => {
                let line = self.config.trigger_line.clone().unwrap_or_default();
                let sources: Vec<String> = camera
                    .dup_available_trigger_sources()
                    .map(|v| v.iter().map(|s| s.to_string()).collect())
                    .unwrap_or_default();
                if !sources.is_empty() && !sources.iter().any(|s| s == &line) {
                    return Err(RigError::Config(format!(
                        "{}: trigger_line '{line}' is not a trigger source of this camera \
                         (it has {})",
                        self.name,
                        sources.join(", ")
                    )));
                }
                camera.set_trigger(&line).map_err(|e| {
                    self.config_error(&format!("setting TriggerSource = {line}"), &e)
                })?
            }
            TriggerMode::FreeRunning => camera
                .clear_triggers()
                .map_err(|e| self.config_error("turning triggers off", &e))?,
        }

        // Stream.
        if camera.is_gv_device() {
            let forced_off = self
                .config
                .options
                .get("packet_socket")
                .is_some_and(|v| v == "off" || v == "false");
            if forced_off || is_loopback_address(self.wanted.as_deref()) {
                camera.gv_set_stream_options(GvStreamOption::PACKET_SOCKET_DISABLED);
            }
        }
        let stream = camera
            .create_stream()
            .map_err(|e| self.config_error("creating the stream", &e))?;
        let payload = camera
            .payload()
            .map_err(|e| self.config_error("reading PayloadSize", &e))?;
        for _ in 0..self.config.buffers {
            stream.push_buffer(Buffer::new_allocate(payload as usize));
        }
        let control_lost = Arc::new(AtomicBool::new(false));
        if let Some(device) = camera.device() {
            let flag = control_lost.clone();
            device.connect_control_lost(move |_| flag.store(true, Ordering::SeqCst));
        }
        tracing::info!(
            camera = %self.name,
            format = %wanted,
            width = w,
            height = h,
            trigger = ?self.config.trigger,
            buffers = self.config.buffers,
            "aravis camera configured"
        );
        self.open = Some(Open {
            camera,
            stream,
            control_lost,
            stats_base: 0,
        });
        Ok(())
    }

    /// Frames the stream lost since acquisition started: buffers that failed, frames dropped
    /// for want of a free buffer (underruns), frames whose packets never came.
    fn stream_lost(open: &Open) -> u64 {
        let s = &open.stream;
        let total = s.info_uint64_by_name("n_failures")
            + s.info_uint64_by_name("n_underruns")
            + s.info_uint64_by_name("n_missing_frames");
        total.saturating_sub(open.stats_base)
    }

    fn lost_now(&self) -> u64 {
        let stream = self.open.as_ref().map(Self::stream_lost).unwrap_or(0);
        self.lost_before + self.gap_lost.max(stream)
    }

    fn disconnected(&mut self, detail: String) -> RigError {
        self.lost_before = self.lost_now();
        self.gap_lost = 0;
        // Drop the device: a later call says so until `reopen`.
        if let Some(open) = self.open.take() {
            open.control_lost.store(true, Ordering::SeqCst);
            drop(open);
        }
        self.acquiring = false;
        RigError::Disconnected {
            device: self.name.clone(),
            detail,
        }
    }

    fn not_open(&self) -> RigError {
        RigError::Disconnected {
            device: self.name.clone(),
            detail: "the device was lost earlier; reopen() it".into(),
        }
    }

    /// Copy a filled buffer into a frame, checking what the camera delivered.
    fn frame_of(&self, buffer: &Buffer) -> Result<FrameData, RigError> {
        if buffer.payload_type() != BufferPayloadType::Image {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!(
                    "delivered a {:?} payload (expected an image)",
                    buffer.payload_type()
                ),
            });
        }
        let delivered = buffer.image_pixel_format();
        if delivered != self.format {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!(
                    "delivered {} (expected {}, as configured)",
                    format_name(delivered),
                    format_name(self.format)
                ),
            });
        }
        let (w, h) = (buffer.image_width(), buffer.image_height());
        if (w as usize, h as usize) != self.size || w <= 0 || h <= 0 {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!(
                    "delivered a {w}x{h} image (expected {}x{})",
                    self.size.0, self.size.1
                ),
            });
        }
        let (w, h) = (w as usize, h as usize);
        let bytes_per_sample = match self.samples {
            Samples::U8 => 1,
            Samples::U16 => 2,
        };
        let (pad_x, _) = buffer.image_padding();
        let row_bytes = w * bytes_per_sample;
        let stride = row_bytes + pad_x.max(0) as usize;
        let data = buffer.image_data();
        if data.len() < stride * (h - 1) + row_bytes {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!(
                    "delivered {} bytes for a {w}x{h} {} image (expected {})",
                    data.len(),
                    format_name(self.format),
                    stride * h
                ),
            });
        }
        let mismatch = |e: fringecast_core::CoreError| RigError::Core(e);
        Ok(match self.samples {
            Samples::U8 if stride == row_bytes => {
                let mut data = data;
                data.truncate(w * h);
                FrameData::U8(Plane::from_vec(w, h, data).map_err(mismatch)?)
            }
            Samples::U8 => {
                let mut out = Vec::with_capacity(w * h);
                for y in 0..h {
                    out.extend_from_slice(&data[y * stride..y * stride + row_bytes]);
                }
                FrameData::U8(Plane::from_vec(w, h, out).map_err(mismatch)?)
            }
            Samples::U16 => {
                let mut out = Vec::with_capacity(w * h);
                for y in 0..h {
                    let row = &data[y * stride..y * stride + row_bytes];
                    out.extend(
                        row.chunks_exact(2)
                            .map(|b| u16::from_le_bytes([b[0], b[1]])),
                    );
                }
                FrameData::U16(Plane::from_vec(w, h, out).map_err(mismatch)?)
            }
        })
    }
}

impl Camera for AravisCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn start(&mut self) -> Result<(), RigError> {
        let Some(open) = self.open.as_mut() else {
            return Err(self.not_open());
        };
        if self.acquiring {
            return Ok(());
        }
        open.stats_base = 0;
        open.stats_base = Self::stream_lost(open);
        if let Err(e) = open.camera.start_acquisition() {
            let gone = is_gone(&e);
            let detail = format!("AcquisitionStart failed: {}", describe(&e));
            return Err(if gone {
                self.disconnected(detail)
            } else {
                RigError::Config(format!("{}: {detail}", self.name))
            });
        }
        self.acquiring = true;
        self.last_frame_id = None;
        self.gap_lost = 0;
        self.lost_before = 0;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), RigError> {
        let Some(open) = self.open.as_ref() else {
            self.acquiring = false;
            return Ok(());
        };
        if !self.acquiring {
            return Ok(());
        }
        self.acquiring = false;
        if let Err(e) = open.camera.stop_acquisition() {
            let detail = format!("AcquisitionStop failed: {}", describe(&e));
            return Err(self.disconnected(detail));
        }
        Ok(())
    }

    fn trigger(&mut self) -> Result<(), RigError> {
        if self.config.trigger != TriggerMode::Software {
            return Err(RigError::Config(format!(
                "{}: trigger() needs trigger = \"software\" (this camera is {:?})",
                self.name, self.config.trigger
            )));
        }
        let Some(open) = self.open.as_ref() else {
            return Err(self.not_open());
        };
        if !self.acquiring {
            return Err(RigError::Config(format!(
                "{}: trigger() before start()",
                self.name
            )));
        }
        if let Err(e) = open.camera.software_trigger() {
            let detail = format!("TriggerSoftware failed: {}", describe(&e));
            return Err(self.disconnected(detail));
        }
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<CameraFrame, RigError> {
        if self.open.is_none() {
            return Err(self.not_open());
        }
        if !self.acquiring {
            return Err(RigError::Config(format!(
                "{}: next_frame() before start()",
                self.name
            )));
        }
        let deadline = Instant::now() + timeout;
        loop {
            let open = self.open.as_ref().ok_or_else(|| self.not_open())?;
            if open.control_lost.load(Ordering::SeqCst) {
                return Err(self.disconnected("the control connection was lost".into()));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            let us = u64::try_from(left.as_micros()).unwrap_or(u64::MAX);
            let Some(buffer) = open.stream.timeout_pop_buffer(us) else {
                // Silent: is the device still there? One register read says.
                let device = open.camera.device();
                let alive = device.map(|d| d.read_register(0).is_ok()).unwrap_or(false);
                if !alive || open.control_lost.load(Ordering::SeqCst) {
                    return Err(self.disconnected(format!(
                        "no frame within {} ms and the device does not answer",
                        timeout.as_millis()
                    )));
                }
                return Err(RigError::Timeout {
                    device: self.name.clone(),
                    waited_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
                });
            };
            let received = Instant::now();
            let status = buffer.status();
            if status != BufferStatus::Success {
                // Counted by the stream statistics (n_failures); the id gap shows it too.
                tracing::debug!(camera = %self.name, ?status, "incomplete buffer dropped");
                open.stream.push_buffer(buffer);
                if Instant::now() >= deadline {
                    return Err(RigError::Timeout {
                        device: self.name.clone(),
                        waited_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
                    });
                }
                continue;
            }
            let frame_id = buffer.frame_id();
            let device_timestamp_ns = buffer.timestamp();
            let data = self.frame_of(&buffer);
            open.stream.push_buffer(buffer);
            let data = data?;
            if let Some(previous) = self.last_frame_id {
                self.gap_lost += frames_between(previous, frame_id);
            }
            self.last_frame_id = Some(frame_id);
            return Ok(CameraFrame {
                data,
                device_timestamp_ns,
                frame_id,
                received,
            });
        }
    }

    fn lost_frames(&self) -> u64 {
        self.lost_now()
    }

    fn reopen(&mut self) -> Result<(), RigError> {
        self.lost_before = self.lost_now();
        self.gap_lost = 0;
        if let Some(open) = self.open.take() {
            if self.acquiring && !open.control_lost.load(Ordering::SeqCst) {
                let _ = open.camera.stop_acquisition();
            }
        }
        self.acquiring = false;
        self.last_frame_id = None;
        let lost_before = self.lost_before;
        self.connect()?;
        self.start()?;
        self.lost_before = lost_before;
        Ok(())
    }
}

impl Drop for AravisCamera {
    fn drop(&mut self) {
        if let Some(open) = self.open.take() {
            if self.acquiring && !open.control_lost.load(Ordering::SeqCst) {
                let _ = open.camera.stop_acquisition();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_map_to_samples() {
        assert_eq!(samples_of_name("Mono8").map(|s| s.1), Some(Samples::U8));
        assert_eq!(samples_of_name("mono12").map(|s| s.1), Some(Samples::U16));
        assert_eq!(samples_of_name("Mono16").map(|s| s.1), Some(Samples::U16));
        assert_eq!(samples_of_name("BayerRG8").map(|s| s.1), Some(Samples::U8));
        assert_eq!(samples_of_name("RGB8"), None);
        assert_eq!(samples_of_name("Mono12Packed"), None);
        assert_eq!(format_name(PixelFormat::MONO_12), "Mono12");
        assert_eq!(format_name(PixelFormat::RGB_8_PACKED), "RGB8");
    }

    #[test]
    fn block_id_gaps() {
        assert_eq!(frames_between(5, 6), 0);
        assert_eq!(frames_between(5, 9), 3);
        assert_eq!(frames_between(65535, 1), 0);
        assert_eq!(frames_between(65534, 2), 2);
        // A restarted counter is not a loss.
        assert_eq!(frames_between(1000, 1), 0);
    }
}
