//! What the server parses from clients: WebSocket text messages (`ClientMessage`), binary
//! access-unit headers, and the file names of `/app/FILE` and `/hls/ID/FILE` requests.
#![no_main]
use fringecast_stream::protocol::{parse_au_header, ClientMessage};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = parse_au_header(data);
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = serde_json::from_str::<ClientMessage>(text);
        let _ = fringecast_stream::web::file(&format!("app/{text}"));
        let _ = fringecast_stream::web::content_type(text);
    }
});
