//! GenICam cameras through Aravis, against the Aravis fake GigE Vision camera
//! (`arv-fake-gv-camera-0.8`, Debian package aravis-tools) on loopback. The fake camera binds
//! GVCP port 3956 on 127.0.0.1, so the tests that run one take turns (FAKE_LOCK).

use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use fringecast_rig::config::{CameraConfig, CameraKind};
use fringecast_rig::{AravisCamera, Camera, FrameData, RigError, TriggerMode};
use fringecast_testkit::x11::have;

const FAKE: &str = "arv-fake-gv-camera-0.8";
static FAKE_LOCK: Mutex<()> = Mutex::new(());

fn skip_without_fake() -> bool {
    if have(FAKE) {
        return false;
    }
    eprintln!("skipping: {FAKE} not found (install the Debian package aravis-tools)");
    true
}

/// A running fake camera, killed on drop (also when a test panics).
struct FakeCamera {
    child: Option<Child>,
    serial: String,
}

impl FakeCamera {
    fn start(serial: &str) -> FakeCamera {
        let child = Command::new(FAKE)
            .args(["-i", "127.0.0.1", "-s", serial])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start arv-fake-gv-camera-0.8");
        FakeCamera {
            child: Some(child),
            serial: serial.to_string(),
        }
    }

    fn id(&self) -> String {
        format!("Aravis-Fake-{}", self.serial)
    }

    fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for FakeCamera {
    fn drop(&mut self) {
        self.kill();
    }
}

fn config(id: &str) -> CameraConfig {
    CameraConfig {
        kind: CameraKind::Aravis,
        id: Some(id.to_string()),
        format: None,
        url: None,
        options: Default::default(),
        pixel_format: Some("Mono8".into()),
        exposure_us: Some(2000.0),
        gain_db: Some(1.0),
        roi: Some([16, 8, 320, 240]),
        trigger: TriggerMode::Software,
        trigger_line: None,
        buffers: 8,
    }
}

/// Open once the fake camera answers (it needs a moment after starting).
fn open_when_up(cfg: &CameraConfig) -> AravisCamera {
    let started = Instant::now();
    loop {
        match AravisCamera::open(cfg) {
            Ok(c) => return c,
            Err(RigError::NotFound { .. }) if started.elapsed() < Duration::from_secs(30) => {
                std::thread::sleep(Duration::from_millis(200));
            }
            Err(e) => panic!("opening the fake camera: {e}"),
        }
    }
}

/// The block id after `id`: GigE Vision 1.x ids are 16 bits and skip 0 when they wrap.
fn next_id(id: u64) -> u64 {
    if id == 0xFFFF {
        1
    } else {
        id + 1
    }
}

fn triggered_frame(cam: &mut AravisCamera) -> fringecast_rig::CameraFrame {
    cam.trigger().expect("software trigger");
    cam.next_frame(Duration::from_secs(5))
        .expect("a frame per trigger")
}

#[test]
fn software_trigger_300_frames_then_kill_and_recover() {
    if skip_without_fake() {
        return;
    }
    let _turn = FAKE_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let serial = format!("T{}", std::process::id() % 100_000);
    let mut fake = FakeCamera::start(&serial);
    let cfg = config(&fake.id());
    let mut cam = open_when_up(&cfg);
    assert!(
        cam.name().contains("Aravis") && cam.name().contains(&fake.id()),
        "name names vendor and id: {}",
        cam.name()
    );
    assert_eq!(cam.size(), (320, 240));
    assert_eq!(cam.pixel_format(), "Mono8");
    cam.start().expect("start");

    let mut ids = Vec::new();
    let mut stamps = Vec::new();
    for _ in 0..300 {
        let f = triggered_frame(&mut cam);
        match &f.data {
            FrameData::U8(p) => assert_eq!(p.size(), (320, 240)),
            FrameData::U16(_) => panic!("Mono8 must give 8-bit frames"),
        }
        ids.push(f.frame_id);
        stamps.push(f.device_timestamp_ns);
    }
    assert_eq!(ids.len(), 300);
    assert_eq!(cam.lost_frames(), 0, "no frame lost");
    for w in ids.windows(2) {
        assert_eq!(w[1], next_id(w[0]), "frame ids consecutive: {ids:?}");
    }
    for w in stamps.windows(2) {
        assert!(w[1] > w[0], "device timestamps strictly increasing");
    }

    // The camera process dies mid-stream.
    fake.kill();
    let err = cam
        .trigger()
        .and_then(|_| cam.next_frame(Duration::from_secs(2)))
        .expect_err("no frame from a dead camera");
    eprintln!("after the camera died: {err}");
    assert!(
        matches!(
            err,
            RigError::Disconnected { .. } | RigError::Timeout { .. }
        ),
        "disconnected or timed out: {err}"
    );
    let text = err.to_string();
    assert!(
        text.contains(&fake.id()),
        "the error names the device: {text}"
    );
    // Until reopened, every call says the device is gone.
    let again = cam
        .next_frame(Duration::from_millis(500))
        .expect_err("still gone");
    assert!(
        matches!(
            again,
            RigError::Disconnected { .. } | RigError::Timeout { .. }
        ),
        "{again}"
    );
    // While it is away, reopen fails with a clear error.
    let away = cam.reopen().expect_err("nothing to reopen yet");
    eprintln!("reopen while it is away: {away}");
    assert!(away.to_string().contains(&fake.id()), "{away}");

    // It comes back: reopen and frames flow again.
    let fake2 = FakeCamera::start(&serial);
    let started = Instant::now();
    while let Err(e) = cam.reopen() {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "reopen after restart: {e}"
        );
        std::thread::sleep(Duration::from_millis(300));
    }
    let mut ids = Vec::new();
    for _ in 0..10 {
        ids.push(triggered_frame(&mut cam).frame_id);
    }
    for w in ids.windows(2) {
        assert_eq!(
            w[1],
            next_id(w[0]),
            "frame ids consecutive after reopen: {ids:?}"
        );
    }
    cam.stop().expect("stop");
    drop(cam);
    drop(fake2);
}

#[test]
fn missing_id_is_not_found_naming_it() {
    let id = format!("No-Such-Camera-{}", std::process::id());
    let err = AravisCamera::open(&config(&id)).expect_err("no such camera");
    assert!(matches!(err, RigError::NotFound { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains(&id), "names the id: {text}");
}

#[test]
fn pixel_formats_fringecast_does_not_read_are_refused() {
    // Before any device is touched: a colour and a packed format.
    for bad in ["RGB8", "Mono12Packed"] {
        let mut cfg = config("any");
        cfg.pixel_format = Some(bad.into());
        let err = AravisCamera::open(&cfg).expect_err("not readable");
        let text = err.to_string();
        assert!(
            matches!(err, RigError::Config(_)) && text.contains(bad) && text.contains("Mono8"),
            "names the format and what is expected: {text}"
        );
    }
}

#[test]
fn fake_camera_formats_hardware_trigger_and_free_running() {
    if skip_without_fake() {
        return;
    }
    let _turn = FAKE_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let serial = format!("F{}", std::process::id() % 100_000);
    let fake = FakeCamera::start(&serial);

    // Mono12 is readable, but the fake camera does not offer it.
    let mut cfg = config(&fake.id());
    cfg.pixel_format = Some("Mono12".into());
    let started = Instant::now();
    let err = loop {
        match AravisCamera::open(&cfg) {
            Err(RigError::NotFound { .. }) if started.elapsed() < Duration::from_secs(30) => {
                std::thread::sleep(Duration::from_millis(200));
            }
            Ok(_) => panic!("the fake camera offers no Mono12"),
            Err(e) => break e,
        }
    };
    let text = err.to_string();
    assert!(
        matches!(err, RigError::Unexpected { .. })
            && text.contains(&fake.id())
            && text.contains("Mono12")
            && text.contains("Mono16"),
        "names the device, the format and what it offers: {text}"
    );

    // Mono16, free running: 16-bit frames, consecutive ids.
    let mut cfg = config(&fake.id());
    cfg.pixel_format = Some("Mono16".into());
    cfg.trigger = TriggerMode::FreeRunning;
    cfg.roi = Some([0, 0, 64, 48]);
    let mut cam = open_when_up(&cfg);
    assert!(
        cam.trigger().is_err(),
        "no software trigger when free running"
    );
    cam.start().expect("start");
    let mut last = None;
    for _ in 0..5 {
        let f = cam
            .next_frame(Duration::from_secs(5))
            .expect("free-running frame");
        match &f.data {
            FrameData::U16(p) => assert_eq!(p.size(), (64, 48)),
            FrameData::U8(_) => panic!("Mono16 must give 16-bit frames"),
        }
        if let Some(prev) = last {
            assert!(f.frame_id > prev, "ids increase");
        }
        last = Some(f.frame_id);
    }
    cam.stop().expect("stop");
    drop(cam);

    // Hardware trigger on Line0: configured, and with no edge on the line the camera is
    // silent but alive (Timeout, not Disconnected).
    let mut cfg = config(&fake.id());
    cfg.trigger = TriggerMode::Hardware;
    cfg.trigger_line = Some("Line0".into());
    let mut cam = open_when_up(&cfg);
    cam.start().expect("start");
    let err = cam
        .next_frame(Duration::from_millis(300))
        .expect_err("no edge, no frame");
    assert!(matches!(err, RigError::Timeout { .. }), "{err}");
    assert!(err.to_string().contains(&fake.id()), "{err}");
    // The camera dies while it waits for an edge: the timeout's check finds it gone.
    let mut fake = fake;
    fake.kill();
    let err = cam
        .next_frame(Duration::from_millis(300))
        .expect_err("dead camera");
    eprintln!("silent camera died: {err}");
    assert!(matches!(err, RigError::Disconnected { .. }), "{err}");
    assert!(err.to_string().contains(&fake.id()), "{err}");
    drop(cam);
    let fake = FakeCamera::start(&serial);
    // A line the camera does not have.
    let mut cfg = config(&fake.id());
    cfg.trigger = TriggerMode::Hardware;
    cfg.trigger_line = Some("Line7".into());
    let started = Instant::now();
    let err = loop {
        match AravisCamera::open(&cfg) {
            Err(RigError::NotFound { .. }) if started.elapsed() < Duration::from_secs(30) => {
                std::thread::sleep(Duration::from_millis(200));
            }
            Ok(_) => panic!("the fake camera has no Line7"),
            Err(e) => break e,
        }
    };
    let text = err.to_string();
    assert!(text.contains("Line7") && text.contains("Line0"), "{text}");
}
