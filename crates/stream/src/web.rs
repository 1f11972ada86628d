//! The embedded browser viewer (see `build.rs`): the files of `web/dist`, compiled in when the
//! web bundle was built before the Rust build (`npm ci && npm run build` in `web/`, which
//! `scripts/test.sh` and `scripts/demo.sh` do), otherwise none, and the server falls back to its
//! placeholder page. `GET /` serves `index.html`; `GET /app/…` the content-hashed scripts and
//! styles it references.

mod generated {
    include!(concat!(env!("OUT_DIR"), "/web_assets.rs"));
}

/// True when the viewer bundle is compiled in.
pub fn bundled() -> bool {
    index().is_some()
}

/// The viewer page, when bundled.
pub fn index() -> Option<&'static [u8]> {
    file("index.html")
}

/// An embedded file by its path under `web/dist` (`app/app-1234abcd.js`).
pub fn file(path: &str) -> Option<&'static [u8]> {
    generated::FILES
        .iter()
        .find(|(p, _)| *p == path)
        .map(|(_, b)| *b)
}

/// Every embedded path.
pub fn paths() -> impl Iterator<Item = &'static str> {
    generated::FILES.iter().map(|(p, _)| *p)
}

/// The `Content-Type` of a served file, by extension.
pub fn content_type(path: &str) -> &'static str {
    let ext = path.rsplit_once('.').map(|(_, e)| e).unwrap_or("");
    match ext.to_ascii_lowercase().as_str() {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "json" | "map" => "application/json",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        "ico" => "image/x-icon",
        "wasm" => "application/wasm",
        "woff2" => "font/woff2",
        "txt" => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn content_types_and_lookup() {
        assert_eq!(
            content_type("app/app-1.js"),
            "text/javascript; charset=utf-8"
        );
        assert_eq!(content_type("index.html"), "text/html; charset=utf-8");
        assert_eq!(content_type("x.CSS"), "text/css; charset=utf-8");
        assert_eq!(content_type("noext"), "application/octet-stream");
        assert!(file("../Cargo.toml").is_none());
        // Either nothing is bundled, or every file is referenced by the page or by another file.
        if index().is_some() {
            for p in paths().filter(|p| p.starts_with("app/")) {
                let needle = format!("/{p}");
                let referenced = paths().filter(|q| q != &p).any(|q| {
                    let b = file(q).unwrap_or_default();
                    b.windows(needle.len()).any(|w| w == needle.as_bytes())
                });
                assert!(referenced, "{p} is not referenced");
            }
        }
    }
}
