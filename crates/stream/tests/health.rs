//! Stream states with fake capture sources: a source that fails, ends or panics takes its
//! stream down (`/healthz` 503 naming it and the reason, `/streams` and `/metrics` say so); a
//! stage after the capture that fails does the same; a source that stalls keeps the stream up
//! as `stalled` (with the reason, also told to WebSocket viewers) and it goes back to `live`
//! when frames flow again. Routing is tested on the `Router` without a socket; the WebSocket
//! part on a loopback port.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use axum::body::Body;
use axum::http::{Request, StatusCode};
use axum::Router;
use futures_util::StreamExt;
use tower::ServiceExt;

use fringecast_io::FrameBuffers;
use fringecast_sim::SceneKind;
use fringecast_stream::protocol::{InitMessage, ServerMessage};
use fringecast_stream::{
    router, CaptureEvent, CaptureImages, CaptureSource, Hub, ServerConfig, Source, SourceInfo,
    SourceSpec, Stream, StreamConfig, StreamError, StreamState,
};

/// The virtual rig's sphere at 320×200: its description and one frame.
fn sphere() -> (SourceInfo, CaptureImages) {
    let src = Source::load(&SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 1,
        camera: Some((320, 200)),
    })
    .unwrap();
    (src.info(), CaptureImages::Planes(src.frames[0].clone()))
}

fn png() -> StreamConfig {
    StreamConfig {
        video: None,
        ..Default::default()
    }
}

/// What the fake source does after its good frames.
#[derive(Clone, Copy, Debug)]
enum Then {
    Fail,
    End,
    Panic,
    /// Frames of the wrong size (the sense stage fails).
    BadFrames,
}

/// A live-like source (it paces itself, 20 ms a frame) that sends `good` frames, then does
/// `then`.
struct Fake {
    info: SourceInfo,
    frame: CaptureImages,
    good: u64,
    index: u64,
    then: Then,
}

impl CaptureSource for Fake {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn next(&mut self, out: &mut CaptureImages) -> Result<CaptureEvent, StreamError> {
        std::thread::sleep(Duration::from_millis(20));
        if self.index >= self.good {
            match self.then {
                Then::Fail => {
                    return Err(StreamError::Config("camera unplugged (test)".into()));
                }
                Then::End => return Ok(CaptureEvent::End),
                Then::Panic => panic!("the fake camera driver panicked (test)"),
                Then::BadFrames => {
                    let n = self.info.patterns.image_count();
                    *out = CaptureImages::Buffers(FrameBuffers::U8(vec![vec![0; 10]; n]));
                    self.index += 1;
                    return Ok(CaptureEvent::Frame {
                        index: self.index - 1,
                        captured_at: SystemTime::now(),
                    });
                }
            }
        }
        *out = self.frame.clone();
        self.index += 1;
        Ok(CaptureEvent::Frame {
            index: self.index - 1,
            captured_at: SystemTime::now(),
        })
    }
}

async fn get(app: &Router, path: &str) -> (StatusCode, String) {
    let res = app
        .clone()
        .oneshot(Request::get(path).body(Body::empty()).unwrap())
        .await
        .unwrap();
    let status = res.status();
    let body = axum::body::to_bytes(res.into_body(), 1 << 22)
        .await
        .unwrap();
    (status, String::from_utf8(body.to_vec()).unwrap())
}

/// Wait (up to a minute: a bound on a hang, not a timing) until the stream is in `name`.
async fn wait_for(hub: &Hub, name: &str) -> StreamState {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let s = hub.health.get();
        if s.name() == name {
            return s;
        }
        assert!(Instant::now() < deadline, "still {s:?}, waited for {name}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn stream_json(body: &str, id: &str) -> serde_json::Value {
    let v: serde_json::Value = serde_json::from_str(body).unwrap();
    v["streams"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == id)
        .cloned()
        .unwrap_or_else(|| panic!("no stream {id} in {body}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_source_takes_its_stream_down_and_healthz_says_which_and_why() {
    let (info, frame) = sphere();
    let good = Stream::start_with(
        "good".into(),
        Source::load(&SourceSpec::Sim {
            scene: SceneKind::Steps,
            loop_frames: 1,
            camera: Some((320, 200)),
        })
        .unwrap(),
        &png(),
    )
    .unwrap();
    let fake = Fake {
        info,
        frame,
        good: 3,
        index: 0,
        then: Then::Fail,
    };
    let bad = Stream::start_source("cam".into(), Box::new(fake), &png()).unwrap();
    let app = router(
        vec![good.hub.clone(), bad.hub.clone()],
        ServerConfig::default(),
    );
    wait_for(&good.hub, "live").await;
    let down = wait_for(&bad.hub, "down").await;
    let reason = down.reason().unwrap().to_string();
    assert!(
        reason.contains("capture") && reason.contains("camera unplugged"),
        "{reason}"
    );
    // the frames before the failure went through
    assert!(bad.hub.metrics.frames_captured.load(Ordering::Relaxed) >= 3);

    let (status, body) = get(&app, "/healthz").await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert!(body.contains("stream cam is down"), "{body}");
    assert!(body.contains("camera unplugged"), "{body}");
    assert!(!body.contains("good"), "a healthy stream is named: {body}");

    let (status, body) = get(&app, "/streams").await;
    assert_eq!(status, StatusCode::OK);
    let cam = stream_json(&body, "cam");
    assert_eq!(cam["state"], "down", "{cam}");
    assert!(
        cam["reason"].as_str().unwrap().contains("camera unplugged"),
        "{cam}"
    );
    assert_eq!(stream_json(&body, "good")["state"], "live", "{body}");

    let (_, body) = get(&app, "/metrics").await;
    assert!(
        body.contains("fringecast_stream_state{stream=\"cam\",state=\"down\"} 1"),
        "{body}"
    );
    assert!(
        body.contains("fringecast_stream_state{stream=\"cam\",state=\"live\"} 0"),
        "{body}"
    );
    assert!(
        body.contains("fringecast_stream_state{stream=\"good\",state=\"live\"} 1"),
        "{body}"
    );

    // without the failed stream, the server is healthy
    let app = router(vec![good.hub.clone()], ServerConfig::default());
    let (status, body) = get(&app, "/healthz").await;
    assert_eq!((status, body.as_str()), (StatusCode::OK, "ok\n"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_source_that_ends_or_panics_and_a_failing_sense_stage_are_recorded() {
    for (then, id, expect) in [
        (
            Then::End,
            "ended",
            "capture stage: the source has no more frames",
        ),
        (Then::Panic, "panicked", "capture stage: the stage panicked"),
        (Then::BadFrames, "badsize", "sense stage"),
    ] {
        let (info, frame) = sphere();
        let fake = Fake {
            info,
            frame,
            good: 2,
            index: 0,
            then,
        };
        let s = Stream::start_source(id.into(), Box::new(fake), &png()).unwrap();
        let app = router(vec![s.hub.clone()], ServerConfig::default());
        let down = wait_for(&s.hub, "down").await;
        assert!(
            down.reason().unwrap().contains(expect),
            "{then:?}: {down:?}"
        );
        let (status, body) = get(&app, "/healthz").await;
        assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{then:?}: {body}");
        assert!(
            body.contains(&format!("stream {id} is down: {expect}")),
            "{body}"
        );
        if let Then::BadFrames = then {
            assert!(body.contains("pixel count"), "{body}");
        }
    }
}

/// A source that sends frames, or says it is stalled while `stall` is set.
struct Stalling {
    info: SourceInfo,
    frame: CaptureImages,
    index: u64,
    stall: Arc<AtomicBool>,
}

impl CaptureSource for Stalling {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn next(&mut self, out: &mut CaptureImages) -> Result<CaptureEvent, StreamError> {
        std::thread::sleep(Duration::from_millis(20));
        if self.stall.load(Ordering::Relaxed) {
            return Ok(CaptureEvent::Stalled {
                reason: "no trigger from the projector (test)".into(),
            });
        }
        *out = self.frame.clone();
        self.index += 1;
        Ok(CaptureEvent::Frame {
            index: self.index - 1,
            captured_at: SystemTime::now(),
        })
    }
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The next `state` message (skipping anything else), up to a minute.
async fn next_state(ws: &mut Ws) -> ServerMessage {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(60), ws.next())
            .await
            .expect("no state message within a minute")
            .unwrap()
            .unwrap();
        if let tokio_tungstenite::tungstenite::Message::Text(t) = m {
            if let Ok(m @ ServerMessage::State { .. }) = serde_json::from_str::<ServerMessage>(&t) {
                return m;
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_source_keeps_its_stream_up_and_it_recovers() {
    let (info, frame) = sphere();
    let stall = Arc::new(AtomicBool::new(false));
    let src = Stalling {
        info,
        frame,
        index: 0,
        stall: stall.clone(),
    };
    let s = Stream::start_source("cam".into(), Box::new(src), &png()).unwrap();
    let hub = s.hub.clone();
    let app = router(vec![hub.clone()], ServerConfig::default());
    wait_for(&hub, "live").await;
    let (_, body) = get(&app, "/streams").await;
    assert_eq!(stream_json(&body, "cam")["reason"], serde_json::Value::Null);

    // a viewer on a socket
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let served = app.clone();
    tokio::spawn(async move {
        axum::serve(
            listener,
            served.into_make_service_with_connect_info::<SocketAddr>(),
        )
        .await
        .unwrap()
    });
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/cam"))
        .await
        .unwrap();
    let first = ws.next().await.unwrap().unwrap();
    let init: InitMessage = serde_json::from_str(first.to_text().unwrap()).unwrap();
    assert_eq!(init.kind, "init");

    stall.store(true, Ordering::Relaxed);
    let st = wait_for(&hub, "stalled").await;
    assert_eq!(st.reason(), Some("no trigger from the projector (test)"));
    let (status, body) = get(&app, "/streams").await;
    assert_eq!(status, StatusCode::OK);
    let cam = stream_json(&body, "cam");
    assert_eq!(cam["state"], "stalled", "{cam}");
    assert_eq!(
        cam["reason"], "no trigger from the projector (test)",
        "{cam}"
    );
    let (_, metrics) = get(&app, "/metrics").await;
    assert!(
        metrics.contains("fringecast_stream_state{stream=\"cam\",state=\"stalled\"} 1"),
        "{metrics}"
    );
    // stalled is not down
    let (status, body) = get(&app, "/healthz").await;
    assert_eq!((status, body.as_str()), (StatusCode::OK, "ok\n"));
    assert_eq!(
        next_state(&mut ws).await,
        ServerMessage::State {
            state: "stalled".into(),
            reason: Some("no trigger from the projector (test)".into())
        }
    );
    // no frame is captured while stalled
    let n = hub.metrics.frames_captured.load(Ordering::Relaxed);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(hub.metrics.frames_captured.load(Ordering::Relaxed), n);

    // a viewer that connects during the stall is told right after the init message
    let (mut late, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/cam"))
        .await
        .unwrap();
    let first = late.next().await.unwrap().unwrap();
    assert!(first.to_text().unwrap().contains("\"init\""));
    let second = late.next().await.unwrap().unwrap();
    let m: ServerMessage = serde_json::from_str(second.to_text().unwrap()).unwrap();
    assert!(
        matches!(m, ServerMessage::State { ref state, .. } if state == "stalled"),
        "{m:?}"
    );

    // frames flow again: live, and the viewers are told
    stall.store(false, Ordering::Relaxed);
    let st = wait_for(&hub, "live").await;
    assert_eq!(st, StreamState::Live);
    assert_eq!(
        next_state(&mut ws).await,
        ServerMessage::State {
            state: "live".into(),
            reason: None
        }
    );
    assert_eq!(
        next_state(&mut late).await,
        ServerMessage::State {
            state: "live".into(),
            reason: None
        }
    );
    let (_, body) = get(&app, "/streams").await;
    assert_eq!(stream_json(&body, "cam")["state"], "live");
    let before = hub.metrics.frames_encoded.load(Ordering::Relaxed);
    let deadline = Instant::now() + Duration::from_secs(60);
    while hub.metrics.frames_encoded.load(Ordering::Relaxed) == before {
        assert!(Instant::now() < deadline, "no frame after the stall");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    drop((ws, late));
    drop(s);
}
