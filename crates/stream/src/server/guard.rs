//! The guard in front of every route: path checks (length, traversal, every path parameter
//! validated before any handler or extractor sees it), the token check and the per-address
//! request rate limit.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::time::Instant;

use axum::extract::rejection::RawPathParamsRejection;
use axum::extract::{ConnectInfo, RawPathParams, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::Shared;

fn peer(req: &Request) -> IpAddr {
    req.extensions()
        .get::<ConnectInfo<SocketAddr>>()
        .map(|c| c.0.ip())
        .unwrap_or(IpAddr::from([127, 0, 0, 1]))
}

/// `given == secret`, in a time that depends only on the secret's length (not on where the
/// first difference is, nor on the length of what was given).
pub(super) fn constant_time_eq(given: &[u8], secret: &[u8]) -> bool {
    let mut diff = u64::from(given.len() != secret.len());
    for (i, s) in secret.iter().enumerate() {
        let g = given.get(i).copied().unwrap_or(!*s);
        diff |= u64::from(g ^ s);
        diff = std::hint::black_box(diff);
    }
    diff == 0
}

/// Longest request path accepted (bytes), and longest path parameter (a stream id, a
/// segment name).
pub const MAX_PATH: usize = 512;
pub const MAX_PARAM: usize = 64;

/// A path parameter the server accepts: 1 to [`MAX_PARAM`] bytes of ASCII letters, digits,
/// `.`, `_` and `-`, and not `.` or `..`.
pub fn valid_param(p: &str) -> bool {
    !p.is_empty()
        && p.len() <= MAX_PARAM
        && p != "."
        && p != ".."
        && p.bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
}

/// Why a request path is refused before routing: too long, a `.`/`..` segment, an encoded
/// slash, backslash or NUL (traversal attempts).
pub fn bad_path(path: &str) -> Option<&'static str> {
    if path.len() > MAX_PATH {
        return Some("the path is too long\n");
    }
    let lower = path.to_ascii_lowercase();
    if path.split('/').any(|s| s == "." || s == "..")
        || path.contains('\\')
        || ["%2f", "%5c", "%00", "%2e"]
            .iter()
            .any(|e| lower.contains(e))
    {
        return Some("no such path (dot segments and encoded separators are refused)\n");
    }
    None
}

/// Path checks, token check and per-IP request rate limit.
pub(super) async fn guard(
    State(st): State<Shared>,
    params: Result<RawPathParams, RawPathParamsRejection>,
    req: Request,
    next: Next,
) -> Response {
    if let Some(why) = bad_path(req.uri().path()) {
        return (StatusCode::BAD_REQUEST, why).into_response();
    }
    let public = req.uri().path().starts_with("/app/");
    // (a CORS preflight carries no credentials and gets no data, only the allowed methods)
    let preflight = req.method() == axum::http::Method::OPTIONS;
    // The route's parameters (a stream id, a segment name), decoded, each checked here so that
    // no handler, and no extractor before its own check, sees a bad one. `/app/{*file}` is a
    // path into the embedded files (nothing from the file system), checked by its handler.
    let params_ok = match &params {
        Ok(p) => public || p.iter().all(|(_, v)| valid_param(v)),
        // (a route without parameters, or the fallback)
        Err(RawPathParamsRejection::MissingPathParams(_)) => true,
        Err(_) => false,
    };
    if !params_ok {
        return (
            StatusCode::BAD_REQUEST,
            format!(
                "a path parameter (stream id, segment name) must be 1 to {MAX_PARAM} ASCII \
                 letters, digits, '.', '_' or '-'\n"
            ),
        )
            .into_response();
    }
    if let (Some(tok), false) = (&st.cfg.token, public || preflight) {
        let from_header = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::to_string);
        let from_query = req.uri().query().and_then(|q| {
            q.split('&')
                .find_map(|kv| kv.strip_prefix("token="))
                .map(str::to_string)
        });
        let ok = [from_header, from_query]
            .into_iter()
            .flatten()
            .any(|t| constant_time_eq(t.as_bytes(), tok.as_bytes()));
        if !ok {
            return (
                StatusCode::UNAUTHORIZED,
                "a token is required: Authorization: Bearer TOKEN or ?token=TOKEN\n",
            )
                .into_response();
        }
    }
    let ip = peer(&req);
    let allowed = match st.buckets.lock() {
        Ok(mut b) => take_token(
            &mut b,
            ip,
            Instant::now(),
            st.cfg.requests_per_second,
            st.cfg.burst,
        ),
        Err(_) => true,
    };
    if !allowed {
        return (
            StatusCode::TOO_MANY_REQUESTS,
            [(header::RETRY_AFTER, "1")],
            "too many requests\n",
        )
            .into_response();
    }
    next.run(req).await
}

/// Addresses whose request buckets are tracked before idle ones are forgotten.
const MAX_TRACKED_ADDRESSES: usize = 4096;

/// One request from `ip` against its token bucket (`burst` tokens, refilled at `rate` per
/// second): true when allowed. The map stays bounded: past [`MAX_TRACKED_ADDRESSES`] the
/// buckets that have refilled are dropped (a full bucket is the same as none), and if every
/// bucket is still refilling, the older half goes (those addresses get a fresh burst).
fn take_token(
    buckets: &mut HashMap<IpAddr, (f64, Instant)>,
    ip: IpAddr,
    now: Instant,
    rate: f64,
    burst: f64,
) -> bool {
    if buckets.len() >= MAX_TRACKED_ADDRESSES && !buckets.contains_key(&ip) {
        buckets.retain(|_, (tokens, t)| {
            *tokens + now.saturating_duration_since(*t).as_secs_f64() * rate < burst
        });
        if buckets.len() >= MAX_TRACKED_ADDRESSES {
            let mut times: Vec<Instant> = buckets.values().map(|v| v.1).collect();
            let mid = times.len() / 2;
            let (_, median, _) = times.select_nth_unstable(mid);
            let median = *median;
            buckets.retain(|_, v| v.1 > median);
        }
    }
    let e = buckets.entry(ip).or_insert((burst, now));
    e.0 = (e.0 + now.saturating_duration_since(e.1).as_secs_f64() * rate).min(burst);
    e.1 = now;
    if e.0 >= 1.0 {
        e.0 -= 1.0;
        true
    } else {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn the_token_compare_is_exact_and_paths_are_validated() {
        assert!(constant_time_eq(b"s3cret", b"s3cret"));
        for bad in [&b"s3creT"[..], b"s3cre", b"s3crett", b"", b"S3cret"] {
            assert!(!constant_time_eq(bad, b"s3cret"), "{bad:?}");
        }
        assert!(valid_param("sphere"));
        assert!(valid_param("seg_12.ts"));
        for bad in [
            "",
            ".",
            "..",
            "a/b",
            "a\\b",
            "é",
            &"x".repeat(MAX_PARAM + 1),
        ] {
            assert!(!valid_param(bad), "{bad:?}");
        }
        assert!(bad_path("/hls/../etc/passwd").is_some());
        assert!(bad_path("/hls/a/%2e%2e%2fpasswd").is_some());
        assert!(bad_path("/app/..%2F..%2Fetc").is_some());
        assert!(bad_path(&format!("/ws/{}", "a".repeat(MAX_PATH))).is_some());
        assert!(bad_path("/hls/sphere/seg_3.ts").is_none());
    }

    #[test]
    fn request_buckets_limit_each_address_and_stay_bounded() {
        let mut b = HashMap::new();
        let t0 = Instant::now();
        let a = IpAddr::from([10, 0, 0, 1]);
        // a burst of 3, then refused until a token refills (1 per second)
        for _ in 0..3 {
            assert!(take_token(&mut b, a, t0, 1.0, 3.0));
        }
        assert!(!take_token(&mut b, a, t0, 1.0, 3.0));
        assert!(take_token(
            &mut b,
            a,
            t0 + Duration::from_millis(1000),
            1.0,
            3.0
        ));
        // another address has its own bucket
        assert!(take_token(
            &mut b,
            IpAddr::from([10, 0, 0, 2]),
            t0,
            1.0,
            3.0
        ));
        // many addresses, all still refilling: the map never grows past the bound
        let mut now = t0;
        for i in 0..3 * MAX_TRACKED_ADDRESSES as u32 {
            now += Duration::from_micros(10);
            let ip = IpAddr::from((0x0b00_0000u32 + i).to_be_bytes());
            assert!(
                take_token(&mut b, ip, now, 1.0, 3.0),
                "a new address gets its burst"
            );
            assert!(b.len() <= MAX_TRACKED_ADDRESSES, "{} buckets", b.len());
        }
        // buckets that have refilled are forgotten first (they are the same as new ones)
        let mut i = 0u32;
        while b.len() < MAX_TRACKED_ADDRESSES {
            i += 1;
            take_token(
                &mut b,
                IpAddr::from((0x0c00_0000u32 + i).to_be_bytes()),
                now,
                1.0,
                3.0,
            );
        }
        let later = now + Duration::from_secs(10);
        assert!(take_token(
            &mut b,
            IpAddr::from([13, 0, 0, 1]),
            later,
            1.0,
            3.0
        ));
        assert!(
            b.len() == 1,
            "{} buckets after every old one refilled",
            b.len()
        );
    }
}
