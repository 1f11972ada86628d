//! Raw HTTP/1.1 requests for server tests: the request line and path go out exactly as given
//! (no normalisation), so tests can send what a browser never would.

use std::net::SocketAddr;

use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// One `GET path` with extra header lines (`Name: value`), `Connection: close`: the status line
/// and headers (as sent), and the body.
pub async fn get_with(addr: SocketAddr, path: &str, headers: &[&str]) -> (String, Vec<u8>) {
    let mut s = tokio::net::TcpStream::connect(addr)
        .await
        .expect("connect to the test server");
    let extra: String = headers.iter().map(|h| format!("{h}\r\n")).collect();
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: x\r\n{extra}Connection: close\r\n\r\n").as_bytes(),
    )
    .await
    .expect("send the request");
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.expect("read the response");
    split_response(&buf)
}

/// One plain `GET path` (see [`get_with`]).
pub async fn get(addr: SocketAddr, path: &str) -> (String, Vec<u8>) {
    get_with(addr, path, &[]).await
}

/// The same from a synchronous test: the whole response as text.
pub fn get_blocking(addr: &str, path: &str) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).expect("connect to the test server");
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes())
        .expect("send the request");
    let mut text = String::new();
    s.read_to_string(&mut text).expect("read the response");
    text
}

fn split_response(buf: &[u8]) -> (String, Vec<u8>) {
    let split = buf
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a response head ending in an empty line");
    (
        String::from_utf8_lossy(&buf[..split]).into_owned(),
        buf[split + 4..].to_vec(),
    )
}
