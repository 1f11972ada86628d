//! Live HLS and the init message over HTTP, served as an origin that HTTP caches and CDNs can
//! carry (docs/streaming.md, "HLS origin"): the playlist with a `max-age` under the segment
//! duration, segments `immutable`, `ETag`/`Last-Modified`, conditional requests (304), single
//! byte ranges (206/416), `HEAD`, CORS, and `EXT-X-PROGRAM-DATE-TIME` on every segment.

use std::time::SystemTime;

use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::response::{IntoResponse, Response};

use super::Shared;
use crate::hub::{http_date, Hub};

/// `Cache-Control` of segments: they never change under their name (sequence numbers are
/// unique across restarts, see [`Hub::sequence_base`]).
pub const SEGMENT_CACHE: &str = "public, max-age=31536000, immutable";
/// `Cache-Control` of the init message: revalidated (by `ETag`) every few seconds, since a
/// restarted server may carry a new calibration under the same URL.
pub const INIT_CACHE: &str = "public, max-age=5";

/// The playlist's `max-age` (s) for a target duration: half of it, rounded down, at least 1 s
/// — always under the segment duration, so a cache collapses the polls of all its viewers into
/// about one origin request per `max-age` while no viewer misses a segment.
pub fn playlist_max_age(target_duration: u64) -> u64 {
    (target_duration / 2).max(1)
}

/// FNV-1a (64 bits): the `ETag` of a text.
fn fnv64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// What to serve: the bytes and their validators.
struct Entity<'a> {
    bytes: Vec<u8>,
    content_type: &'static str,
    cache: String,
    etag: String,
    modified: Option<SystemTime>,
    req: &'a HeaderMap,
}

/// The CORS headers for a request from `origin`: `*` when the server has no `--allow-origin`
/// list, else the request's origin echoed when it is in the list (with `Vary: Origin`), else
/// none.
fn cors(st: &super::AppState, req: &HeaderMap, out: &mut HeaderMap) {
    let allowed = &st.cfg.allowed_origins;
    let value = if allowed.is_empty() {
        Some(HeaderValue::from_static("*"))
    } else {
        out.insert(header::VARY, HeaderValue::from_static("Origin"));
        req.get(header::ORIGIN)
            .and_then(|o| o.to_str().ok())
            .filter(|o| allowed.iter().any(|a| a.eq_ignore_ascii_case(o)))
            .and_then(|o| HeaderValue::from_str(o).ok())
    };
    if let Some(v) = value {
        out.insert(header::ACCESS_CONTROL_ALLOW_ORIGIN, v);
        out.insert(
            header::ACCESS_CONTROL_EXPOSE_HEADERS,
            HeaderValue::from_static("Content-Length, Content-Range, ETag, Last-Modified, Age"),
        );
    }
}

/// A single byte range of `len` bytes: `Ok(None)` for none (or one the server ignores: several
/// ranges, another unit, bad syntax, as RFC 9110 allows), `Err(())` when unsatisfiable.
#[allow(clippy::result_unit_err)]
pub fn byte_range(value: Option<&str>, len: u64) -> Result<Option<(u64, u64)>, ()> {
    let Some(spec) = value.and_then(|v| v.trim().strip_prefix("bytes=")) else {
        return Ok(None);
    };
    if spec.contains(',') {
        return Ok(None);
    }
    let Some((a, b)) = spec.trim().split_once('-') else {
        return Ok(None);
    };
    let (a, b) = (a.trim(), b.trim());
    let range = if a.is_empty() {
        // the last b bytes
        let Ok(n) = b.parse::<u64>() else {
            return Ok(None);
        };
        if n == 0 || len == 0 {
            return Err(());
        }
        (len.saturating_sub(n), len - 1)
    } else {
        let Ok(start) = a.parse::<u64>() else {
            return Ok(None);
        };
        let end = if b.is_empty() {
            len.saturating_sub(1)
        } else {
            match b.parse::<u64>() {
                Ok(e) if e >= start => e.min(len.saturating_sub(1)),
                _ => return Ok(None),
            }
        };
        if start >= len {
            return Err(());
        }
        (start, end)
    };
    Ok(Some(range))
}

fn respond(st: &super::AppState, e: Entity<'_>) -> Response {
    let mut h = HeaderMap::new();
    cors(st, e.req, &mut h);
    let cache = if st.cfg.token.is_some() {
        // a shared cache must not hand a token-protected response to anyone who asks
        e.cache.replacen("public", "private", 1)
    } else {
        e.cache
    };
    if let Ok(v) = HeaderValue::from_str(&cache) {
        h.insert(header::CACHE_CONTROL, v);
    }
    if let Ok(v) = HeaderValue::from_str(&e.etag) {
        h.insert(header::ETAG, v);
    }
    let modified = e.modified.map(http_date);
    if let Some(v) = modified
        .as_deref()
        .and_then(|m| HeaderValue::from_str(m).ok())
    {
        h.insert(header::LAST_MODIFIED, v);
    }
    h.insert(header::ACCEPT_RANGES, HeaderValue::from_static("bytes"));
    let text = |n: header::HeaderName| e.req.get(n).and_then(|v| v.to_str().ok());
    let not_modified = match text(header::IF_NONE_MATCH) {
        Some(inm) => inm
            .split(',')
            .map(|t| t.trim().trim_start_matches("W/"))
            .any(|t| t == "*" || t == e.etag),
        None => text(header::IF_MODIFIED_SINCE).is_some_and(|ims| Some(ims) == modified.as_deref()),
    };
    if not_modified {
        return (StatusCode::NOT_MODIFIED, h).into_response();
    }
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(e.content_type),
    );
    let len = e.bytes.len() as u64;
    match byte_range(text(header::RANGE), len) {
        Ok(None) => {
            h.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
            (StatusCode::OK, h, Body::from(e.bytes)).into_response()
        }
        Ok(Some((a, b))) => {
            if let Ok(v) = HeaderValue::from_str(&format!("bytes {a}-{b}/{len}")) {
                h.insert(header::CONTENT_RANGE, v);
            }
            h.insert(header::CONTENT_LENGTH, HeaderValue::from(b - a + 1));
            let part = e.bytes[a as usize..=b as usize].to_vec();
            (StatusCode::PARTIAL_CONTENT, h, Body::from(part)).into_response()
        }
        Err(()) => {
            if let Ok(v) = HeaderValue::from_str(&format!("bytes */{len}")) {
                h.insert(header::CONTENT_RANGE, v);
            }
            h.remove(header::CACHE_CONTROL);
            (
                StatusCode::RANGE_NOT_SATISFIABLE,
                h,
                format!("the range is outside the {len} bytes\n"),
            )
                .into_response()
        }
    }
}

fn error(
    st: &super::AppState,
    req: &HeaderMap,
    status: StatusCode,
    text: &'static str,
) -> Response {
    let mut h = HeaderMap::new();
    cors(st, req, &mut h);
    // errors are never cached: the segment may exist in a moment
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    if status == StatusCode::SERVICE_UNAVAILABLE {
        h.insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
    }
    (status, h, text).into_response()
}

/// `OPTIONS` on an HLS or init URL: the CORS preflight (methods, the `Range` and
/// `Authorization` headers).
pub(super) async fn preflight(State(st): State<Shared>, req: HeaderMap) -> Response {
    let mut h = HeaderMap::new();
    cors(&st, &req, &mut h);
    h.insert(
        header::ACCESS_CONTROL_ALLOW_METHODS,
        HeaderValue::from_static("GET, HEAD, OPTIONS"),
    );
    h.insert(
        header::ACCESS_CONTROL_ALLOW_HEADERS,
        HeaderValue::from_static("Range, Authorization, If-None-Match, If-Modified-Since"),
    );
    h.insert(
        header::ACCESS_CONTROL_MAX_AGE,
        HeaderValue::from_static("86400"),
    );
    (StatusCode::NO_CONTENT, h).into_response()
}

/// `GET /streams/{id}/init.json`: the init message (the same JSON as the WebSocket's first
/// message), cacheable and validated by its `ETag`.
pub(super) async fn init_json(
    State(st): State<Shared>,
    Path(id): Path<String>,
    req: HeaderMap,
) -> Response {
    let Some(hub) = st.hub(&id) else {
        return error(&st, &req, StatusCode::NOT_FOUND, "no such stream\n");
    };
    Hub::add(&hub.metrics.init_requests, 1);
    let bytes = hub.init.as_bytes().to_vec();
    respond(
        &st,
        Entity {
            etag: format!("\"i{:016x}\"", fnv64(&bytes)),
            bytes,
            content_type: "application/json",
            cache: INIT_CACHE.into(),
            modified: Some(hub.started),
            req: &req,
        },
    )
}

/// The `_HLS_msn` and `_HLS_part` of a blocking playlist request (RFC 8216bis 6.2.5.2):
/// `Ok(None)` without them, `Err` for malformed values (or a part without a sequence number).
#[allow(clippy::type_complexity)]
pub fn blocking_params(query: Option<&str>) -> Result<Option<(u64, Option<u32>)>, &'static str> {
    let (mut msn, mut part) = (None, None);
    for kv in query.unwrap_or("").split('&') {
        let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
        match k {
            "_HLS_msn" => msn = Some(v.parse::<u64>().map_err(|_| "_HLS_msn is not a number")?),
            "_HLS_part" => part = Some(v.parse::<u32>().map_err(|_| "_HLS_part is not a number")?),
            _ => {}
        }
    }
    match (msn, part) {
        (None, Some(_)) => Err("_HLS_part without _HLS_msn"),
        (None, None) => Ok(None),
        (Some(m), p) => Ok(Some((m, p))),
    }
}

/// How long a blocking playlist or preload-hinted part request waits: three target durations
/// (RFC 8216bis), at most 6 s; then 503.
fn block_timeout(hub: &Hub) -> std::time::Duration {
    let target = hub.target_duration().unwrap_or(1);
    std::time::Duration::from_secs((3 * target).clamp(1, 6))
}

/// `GET /hls/{id}/{file}`: the stream's playlist (`index.m3u8`), its master playlist when it
/// has a ladder (`master.m3u8`), segments, parts and init segments.
pub(super) async fn hls(
    State(st): State<Shared>,
    Path((id, file)): Path<(String, String)>,
    method: Method,
    uri: axum::http::Uri,
    req: HeaderMap,
) -> Response {
    if !super::valid_param(&id) || !super::valid_param(&file) {
        return (StatusCode::BAD_REQUEST, "not a stream id or segment name\n").into_response();
    }
    let Some(hub) = st.hub(&id) else {
        return error(&st, &req, StatusCode::NOT_FOUND, "no such stream\n");
    };
    if file == "master.m3u8" {
        return master(&st, &hub, method, &req);
    }
    serve_file(&st, hub, &file, method, &uri, &req).await
}

/// `GET /hls/{id}/{rendition}/{file}`: the same for one of the other renditions of a ladder.
pub(super) async fn hls_rendition(
    State(st): State<Shared>,
    Path((id, rendition, file)): Path<(String, String, String)>,
    method: Method,
    uri: axum::http::Uri,
    req: HeaderMap,
) -> Response {
    if !super::valid_param(&id)
        || !crate::hub::Rendition::valid_name(&rendition)
        || !super::valid_param(&file)
    {
        return (
            StatusCode::BAD_REQUEST,
            "not a stream id, rendition name or segment name\n",
        )
            .into_response();
    }
    let Some(hub) = st.hub(&id) else {
        return error(&st, &req, StatusCode::NOT_FOUND, "no such stream\n");
    };
    let Some(r) = hub.rendition_hub(&rendition) else {
        return error(
            &st,
            &req,
            StatusCode::NOT_FOUND,
            "no such rendition (the stream's ladder lists them: master.m3u8)\n",
        );
    };
    serve_file(&st, r, &file, method, &uri, &req).await
}

/// The master playlist of a stream with a ladder (see [`Hub::master_playlist`]): cached as
/// briefly as the media playlists, since its measured rates change with each segment.
fn master(st: &super::AppState, hub: &Hub, method: Method, req: &HeaderMap) -> Response {
    if hub.renditions.is_empty() {
        return error(
            st,
            req,
            StatusCode::NOT_FOUND,
            "this stream has no ladder (serve --ladder or --rendition): its playlist is index.m3u8\n",
        );
    }
    Hub::add(&hub.metrics.hls_requests, 1);
    Hub::add(&hub.metrics.hls_playlist_requests, 1);
    let Some(p) = hub.master_playlist() else {
        return error(
            st,
            req,
            StatusCode::SERVICE_UNAVAILABLE,
            "no segment yet in every rendition\n",
        );
    };
    if method != Method::HEAD {
        Hub::add(&hub.metrics.bytes_sent_hls, p.len() as u64);
    }
    let target = hub.target_duration().unwrap_or(1);
    let bytes = p.into_bytes();
    respond(
        st,
        Entity {
            etag: format!("\"v{:016x}\"", fnv64(&bytes)),
            bytes,
            content_type: "application/vnd.apple.mpegurl",
            cache: format!("public, max-age={}", playlist_max_age(target)),
            modified: Some(hub.started),
            req,
        },
    )
}

/// One file of a hub's HLS (the stream's own or a rendition's).
async fn serve_file(
    st: &super::AppState,
    hub: std::sync::Arc<Hub>,
    file: &str,
    method: Method,
    uri: &axum::http::Uri,
    req: &HeaderMap,
) -> Response {
    use crate::hub::{HlsFile, HlsFormat};
    let Some(format) = hub.hls_format else {
        return error(
            st,
            req,
            StatusCode::NOT_FOUND,
            "this stream's codec cannot be carried by HLS\n",
        );
    };
    Hub::add(&hub.metrics.hls_requests, 1);
    let head = method == Method::HEAD;
    let sent = |n: usize| {
        if !head {
            Hub::add(&hub.metrics.bytes_sent_hls, n as u64);
        }
    };
    if file == "index.m3u8" {
        Hub::add(&hub.metrics.hls_playlist_requests, 1);
        let blocking = match blocking_params(uri.query()) {
            Ok(b) => b,
            Err(why) => return error(st, req, StatusCode::BAD_REQUEST, why),
        };
        if let Some((msn, part)) = blocking {
            if hub.low_latency.is_none() {
                return error(
                    st,
                    req,
                    StatusCode::BAD_REQUEST,
                    "this stream has no Low-Latency HLS (serve --ll-hls): no blocking reload\n",
                );
            }
            // RFC 8216bis: a sequence number more than two past the last one is refused at once
            let last = hub.next_part().map(|(open, _)| open - 1);
            if last.is_some_and(|l| msn > l + 2) {
                return error(
                    st,
                    req,
                    StatusCode::BAD_REQUEST,
                    "_HLS_msn is more than two segments past the playlist's last\n",
                );
            }
            if !hub.holds(msn, part) {
                Hub::add(&hub.metrics.hls_blocking_requests, 1);
                let timeout = block_timeout(&hub);
                if !hub.wait_until(timeout, |h| h.holds(msn, part)).await {
                    return error(
                        st,
                        req,
                        StatusCode::SERVICE_UNAVAILABLE,
                        "the segment or part asked for did not come in time\n",
                    );
                }
            }
        }
        let Some((p, modified)) = hub.playlist_and_time() else {
            return error(st, req, StatusCode::SERVICE_UNAVAILABLE, "no segment yet\n");
        };
        let target = p
            .lines()
            .find_map(|l| l.strip_prefix("#EXT-X-TARGETDURATION:"))
            .and_then(|t| t.parse().ok())
            .unwrap_or(1);
        sent(p.len());
        let bytes = p.into_bytes();
        // A blocking reload's answer (a unique URL per part) stays right for anyone who asks
        // the same: a cache may keep it for the whole window; a plain poll only under the
        // segment duration.
        let cache = if blocking.is_some() {
            format!("public, max-age={}", 6 * target)
        } else {
            format!("public, max-age={}", playlist_max_age(target))
        };
        return respond(
            st,
            Entity {
                etag: format!("\"p{:016x}\"", fnv64(&bytes)),
                bytes,
                content_type: "application/vnd.apple.mpegurl",
                cache,
                modified: Some(modified),
                req,
            },
        );
    }
    let parsed = HlsFile::parse(file);
    match parsed {
        Some(HlsFile::Segment(n, f)) if f == format => {
            Hub::add(&hub.metrics.hls_segment_requests, 1);
            match hub.live_segment(n) {
                Some(seg) => {
                    sent(seg.bytes.len());
                    respond(
                        st,
                        Entity {
                            etag: format!("\"s{}-{:x}\"", seg.sequence, seg.bytes.len()),
                            bytes: seg.bytes.as_ref().clone(),
                            content_type: match format {
                                HlsFormat::Ts => "video/mp2t",
                                HlsFormat::Fmp4 => "video/mp4",
                            },
                            cache: SEGMENT_CACHE.into(),
                            modified: Some(seg.completed),
                            req,
                        },
                    )
                }
                None => error(
                    st,
                    req,
                    StatusCode::NOT_FOUND,
                    "no such segment (it may have left the window)\n",
                ),
            }
        }
        Some(HlsFile::Part(n, k)) if hub.low_latency.is_some() => {
            Hub::add(&hub.metrics.hls_part_requests, 1);
            // the part the playlist hints (EXT-X-PRELOAD-HINT) is held until it is there
            if hub.live_part(n, k).is_none() && hub.next_part() == Some((n, k)) {
                Hub::add(&hub.metrics.hls_blocking_requests, 1);
                let timeout = block_timeout(&hub);
                hub.wait_until(timeout, |h| h.live_part(n, k).is_some())
                    .await;
            }
            match hub.live_part(n, k) {
                Some(p) => {
                    sent(p.bytes.len());
                    respond(
                        st,
                        Entity {
                            etag: format!("\"q{n}-{k}-{:x}\"", p.bytes.len()),
                            bytes: p.bytes.as_ref().clone(),
                            content_type: "video/mp4",
                            cache: SEGMENT_CACHE.into(),
                            modified: None,
                            req,
                        },
                    )
                }
                None => error(
                    st,
                    req,
                    StatusCode::NOT_FOUND,
                    "no such part (it may have left the window, or is not the next one)\n",
                ),
            }
        }
        Some(HlsFile::Map(n)) if format == HlsFormat::Fmp4 => match hub.map(n) {
            Some(m) => {
                sent(m.bytes.len());
                respond(
                    st,
                    Entity {
                        etag: format!("\"m{n}-{:016x}\"", fnv64(&m.bytes)),
                        bytes: m.bytes.as_ref().clone(),
                        content_type: "video/mp4",
                        cache: SEGMENT_CACHE.into(),
                        modified: Some(hub.started),
                        req,
                    },
                )
            }
            None => error(st, req, StatusCode::NOT_FOUND, "no such init segment\n"),
        },
        _ => {
            Hub::add(&hub.metrics.hls_segment_requests, 1);
            error(
                st,
                req,
                StatusCode::NOT_FOUND,
                "no such file in this stream's HLS\n",
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_ranges_follow_rfc_9110() {
        assert_eq!(byte_range(None, 100), Ok(None));
        assert_eq!(byte_range(Some("bytes=0-9"), 100), Ok(Some((0, 9))));
        assert_eq!(byte_range(Some("bytes=90-"), 100), Ok(Some((90, 99))));
        assert_eq!(byte_range(Some("bytes=-10"), 100), Ok(Some((90, 99))));
        assert_eq!(byte_range(Some("bytes=-500"), 100), Ok(Some((0, 99))));
        assert_eq!(byte_range(Some("bytes=50-500"), 100), Ok(Some((50, 99))));
        assert_eq!(byte_range(Some("bytes=100-"), 100), Err(()));
        assert_eq!(byte_range(Some("bytes=-0"), 100), Err(()));
        // ignored: several ranges, other units, nonsense, a backwards range
        for ignored in [
            "bytes=0-1,5-6",
            "items=0-1",
            "bytes=x-1",
            "bytes=9-3",
            "bytes=5",
        ] {
            assert_eq!(byte_range(Some(ignored), 100), Ok(None), "{ignored}");
        }
    }

    #[test]
    fn blocking_reload_parameters_are_parsed_or_refused() {
        assert_eq!(blocking_params(None), Ok(None));
        assert_eq!(blocking_params(Some("token=x")), Ok(None));
        assert_eq!(blocking_params(Some("_HLS_msn=7")), Ok(Some((7, None))));
        assert_eq!(
            blocking_params(Some("token=x&_HLS_msn=7&_HLS_part=2")),
            Ok(Some((7, Some(2))))
        );
        for bad in [
            "_HLS_part=1",
            "_HLS_msn=x",
            "_HLS_msn=1&_HLS_part=-1",
            "_HLS_msn=",
        ] {
            assert!(blocking_params(Some(bad)).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_playlist_max_age_stays_under_the_segment_duration() {
        for target in 1..=10u64 {
            let a = playlist_max_age(target);
            assert!(a >= 1 && (a < target || target == 1), "{target} → {a}");
        }
    }
}
