//! HTTPS and WSS (docs/tls.md): a server with a self-signed certificate answers an HTTPS GET
//! and sends the init message over WSS to a client that trusts that certificate (and only to
//! one that does); bad, unreadable and mismatched certificate/key files fail with messages that
//! name the file and what it should hold.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;

use futures_util::StreamExt;
use rustls::pki_types::{CertificateDer, ServerName};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_rustls::TlsConnector;

use fringecast_sim::SceneKind;
use fringecast_stream::protocol::InitMessage;
use fringecast_stream::{
    serve_on, ServerConfig, SourceSpec, Stream, StreamConfig, StreamError, TlsIdentity,
};

async fn start(id: TlsIdentity) -> (SocketAddr, Stream, tokio::sync::oneshot::Sender<()>) {
    let spec = SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 2,
        camera: None,
    };
    let stream = Stream::start(
        &spec,
        &StreamConfig {
            video: None,
            ..Default::default()
        },
    )
    .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let cfg = ServerConfig {
        tls: Some(id),
        ..Default::default()
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let hubs = vec![stream.hub.clone()];
    tokio::spawn(async move {
        serve_on(listener, hubs, cfg, async {
            let _ = stopped.await;
        })
        .await
        .unwrap()
    });
    (addr, stream, stop)
}

/// A client that trusts exactly `cert_pem`.
fn connector(cert_pem: &str) -> TlsConnector {
    use rustls::pki_types::pem::PemObject;
    let mut roots = rustls::RootCertStore::empty();
    for c in CertificateDer::pem_slice_iter(cert_pem.as_bytes()) {
        roots.add(c.unwrap()).unwrap();
    }
    let cfg = rustls::ClientConfig::builder_with_provider(
        fringecast_stream::server::tls::ring_provider(),
    )
    .with_safe_default_protocol_versions()
    .unwrap()
    .with_root_certificates(roots)
    .with_no_client_auth();
    TlsConnector::from(Arc::new(cfg))
}

async fn https_get(
    c: &TlsConnector,
    addr: SocketAddr,
    name: &str,
    path: &str,
) -> std::io::Result<(String, Vec<u8>)> {
    let tcp = tokio::net::TcpStream::connect(addr).await?;
    let mut s = c
        .connect(ServerName::try_from(name.to_string()).unwrap(), tcp)
        .await?;
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: {name}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .await?;
    let mut buf = Vec::new();
    match s.read_to_end(&mut buf).await {
        Ok(_) => {}
        // A peer that closes without close_notify after the whole response.
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof && !buf.is_empty() => {}
        Err(e) => return Err(e),
    }
    let end = buf
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("an HTTP response head");
    Ok((
        String::from_utf8_lossy(&buf[..end]).into_owned(),
        buf[end + 4..].to_vec(),
    ))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn https_get_and_wss_init_with_a_self_signed_certificate() {
    let id = TlsIdentity::from_self_signed(Some("127.0.0.1:0".parse().unwrap())).unwrap();
    assert!(id.names.iter().any(|n| n == "localhost"), "{:?}", id.names);
    assert!(id.names.iter().any(|n| n == "127.0.0.1"), "{:?}", id.names);
    assert_eq!(id.fingerprint_sha256.len(), 32 * 3 - 1);
    let pem = id.cert_pem.clone();
    let (addr, _stream, stop) = start(id).await;
    let c = connector(&pem);

    // HTTPS, by DNS name and by IP address (both are in the certificate).
    for name in ["localhost", "127.0.0.1"] {
        let (head, body) = https_get(&c, addr, name, "/streams").await.unwrap();
        assert!(head.starts_with("HTTP/1.1 200"), "{head}");
        let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
        assert_eq!(v["streams"][0]["id"], "sphere", "{v}");
    }
    let (head, body) = https_get(&c, addr, "localhost", "/").await.unwrap();
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(
        String::from_utf8_lossy(&body).contains("<html"),
        "not a page"
    );

    // WSS: the init message over the same TLS.
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let tls = c
        .connect(ServerName::try_from("localhost").unwrap(), tcp)
        .await
        .unwrap();
    let (mut ws, resp) =
        tokio_tungstenite::client_async(format!("wss://localhost:{}/ws/sphere", addr.port()), tls)
            .await
            .unwrap();
    assert_eq!(resp.status(), 101);
    let first = ws.next().await.unwrap().unwrap();
    let init: InitMessage = serde_json::from_str(first.to_text().unwrap()).unwrap();
    assert_eq!(init.kind, "init");
    assert_eq!(init.stream, "sphere");
    assert!(init.width > 0 && init.height > 0);

    // A client that trusts another certificate refuses this server.
    let other = TlsIdentity::self_signed(&["localhost".into()]).unwrap();
    let e = https_get(&connector(&other.cert_pem), addr, "localhost", "/streams")
        .await
        .unwrap_err();
    assert!(
        e.to_string().contains("certificate"),
        "unexpected error: {e}"
    );
    // A name the certificate does not carry is refused too.
    assert!(https_get(&c, addr, "example.invalid", "/streams")
        .await
        .is_err());

    // Plain HTTP on the TLS port gets no HTTP response.
    let mut tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    tcp.write_all(b"GET /streams HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut buf = Vec::new();
    let _ = tcp.read_to_end(&mut buf).await;
    assert!(
        !buf.starts_with(b"HTTP/1.1 200"),
        "{}",
        String::from_utf8_lossy(&buf)
    );
    let _ = stop.send(());
}

/// A PEM certificate and its PKCS#8 key, made by rcgen.
fn pair(name: &str) -> (String, String) {
    let k = rcgen::generate_simple_self_signed(vec![name.to_string()]).unwrap();
    (k.cert.pem(), k.signing_key.serialize_pem())
}

fn load(dir: &Path, cert: &str, key: &str) -> Result<TlsIdentity, StreamError> {
    let (c, k) = (dir.join("cert.pem"), dir.join("key.pem"));
    std::fs::write(&c, cert).unwrap();
    std::fs::write(&k, key).unwrap();
    TlsIdentity::from_pem_files(&c, &k)
}

#[test]
fn good_files_load_and_bad_files_fail_with_clear_messages() {
    let dir = tempfile::tempdir().unwrap();
    let (cert, key) = pair("localhost");
    let (_, other_key) = pair("localhost");

    // Good: the pair, and the fingerprint is the certificate's.
    let id = load(dir.path(), &cert, &key).unwrap();
    let again = load(dir.path(), &cert, &key).unwrap();
    assert_eq!(id.fingerprint_sha256, again.fingerprint_sha256);

    let msg = |r: Result<TlsIdentity, StreamError>| match r {
        Ok(_) => panic!("loaded"),
        Err(e) => e.to_string(),
    };
    let cert_path = dir.path().join("cert.pem").display().to_string();
    let key_path = dir.path().join("key.pem").display().to_string();

    // Unreadable: a file that is not there.
    let missing = dir.path().join("nope.pem");
    let m = msg(TlsIdentity::from_pem_files(
        &missing,
        &dir.path().join("key.pem"),
    ));
    assert!(
        m.contains("certificate file") && m.contains("nope.pem"),
        "{m}"
    );
    let m = msg(TlsIdentity::from_pem_files(
        &dir.path().join("cert.pem"),
        &missing,
    ));
    assert!(
        m.contains("private key file") && m.contains("nope.pem"),
        "{m}"
    );

    // Not PEM at all.
    let m = msg(load(dir.path(), "hello, world\n", &key));
    assert!(
        m.contains(&cert_path)
            && m.contains("expected a PEM certificate chain")
            && m.contains("no PEM section"),
        "{m}"
    );
    // Key and certificate swapped: each file names what it holds instead.
    let m = msg(load(dir.path(), &key, &cert));
    assert!(
        m.contains(&cert_path) && m.contains("certificate chain") && m.contains("private key"),
        "{m}"
    );
    let m = msg(load(dir.path(), &cert, &cert));
    assert!(
        m.contains(&key_path)
            && m.contains("expected a PEM private key")
            && m.contains("only a certificate"),
        "{m}"
    );
    // A truncated PEM section.
    let cut = &cert[..cert.len() / 2];
    let m = msg(load(dir.path(), cut, &key));
    assert!(m.contains(&cert_path) && m.contains("malformed PEM"), "{m}");
    // A key that is not the certificate's.
    let m = msg(load(dir.path(), &cert, &other_key));
    assert!(
        m.contains(&key_path) && m.contains(&cert_path) && m.contains("does not belong"),
        "{m}"
    );
    // Garbage inside a well-formed key section.
    let bad_key = "-----BEGIN PRIVATE KEY-----\nAAAA\n-----END PRIVATE KEY-----\n";
    let m = msg(load(dir.path(), &cert, bad_key));
    assert!(m.contains(&key_path) && m.contains("private key"), "{m}");
}
