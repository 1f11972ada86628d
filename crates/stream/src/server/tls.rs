//! HTTPS and WSS: a TLS identity (certificate chain + private key) from PEM files or made on the
//! spot (self-signed, for the machine's names and addresses), and a listener that runs the TLS
//! handshake off the accept loop and hands axum finished TLS streams (docs/tls.md).
//!
//! rustls on the `ring` provider; TLS 1.2 and 1.3; ALPN `http/1.1` (the server speaks HTTP/1.1,
//! and WebSocket upgrades need it).

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rustls::pki_types::pem::{PemObject, SectionKind};
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio_rustls::server::TlsStream;
use tokio_rustls::TlsAcceptor;

use crate::StreamError;

/// The largest certificate or key file read (a chain of a few certificates is a few kB).
pub const MAX_PEM_BYTES: u64 = 1 << 20;
/// A client that has not finished its TLS handshake in this time is dropped.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);
/// Validity of a self-signed certificate (Apple's platforms refuse server certificates valid
/// for more than 825 days, browsers warn beyond 398).
pub const SELF_SIGNED_DAYS: i64 = 365;

/// A server certificate chain and its private key, ready to serve.
#[derive(Clone)]
pub struct TlsIdentity {
    config: Arc<rustls::ServerConfig>,
    /// SHA-256 of the end-entity certificate (DER), upper-case hex in colon-separated pairs, as
    /// browsers show it.
    pub fingerprint_sha256: String,
    /// The end-entity certificate as PEM (for a client to trust; no key).
    pub cert_pem: String,
    /// The DNS names and IP addresses a self-signed certificate was made for (empty for a
    /// certificate from files).
    pub names: Vec<String>,
}

impl std::fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlsIdentity")
            .field("fingerprint_sha256", &self.fingerprint_sha256)
            .field("names", &self.names)
            .finish_non_exhaustive()
    }
}

fn pem_kind(k: &SectionKind) -> &'static str {
    match k {
        SectionKind::Certificate => "a certificate",
        SectionKind::PublicKey => "a public key",
        SectionKind::RsaPrivateKey => "an RSA private key",
        SectionKind::PrivateKey => "a PKCS#8 private key",
        SectionKind::EcPrivateKey => "an EC private key",
        SectionKind::Crl => "a certificate revocation list",
        SectionKind::Csr => "a certificate signing request",
        SectionKind::EchConfigList => "an ECH configuration",
        _ => "an unknown PEM section",
    }
}

fn pem_error(path: &Path, expected: &'static str, found: String) -> StreamError {
    StreamError::TlsPem {
        path: path.to_path_buf(),
        expected,
        found,
    }
}

/// The PEM sections of `bytes` (read from `path`, for the messages).
fn sections(
    bytes: &[u8],
    path: &Path,
    expected: &'static str,
) -> Result<Vec<(SectionKind, Vec<u8>)>, StreamError> {
    let mut out = Vec::new();
    for s in <(SectionKind, Vec<u8>)>::pem_slice_iter(bytes) {
        match s {
            Ok(s) => out.push(s),
            Err(e) => return Err(pem_error(path, expected, format!("malformed PEM ({e})"))),
        }
    }
    if out.is_empty() {
        return Err(pem_error(
            path,
            expected,
            "no PEM section (no -----BEGIN … ----- line)".into(),
        ));
    }
    Ok(out)
}

fn found(secs: &[(SectionKind, Vec<u8>)]) -> String {
    let kinds: Vec<_> = secs.iter().map(|(k, _)| pem_kind(k)).collect();
    format!("only {}", kinds.join(", "))
}

/// Read a PEM file of at most [`MAX_PEM_BYTES`].
fn read_pem_file(path: &Path, what: &'static str) -> Result<Vec<u8>, StreamError> {
    use std::io::Read;
    let io = |error| StreamError::TlsFile {
        path: path.to_path_buf(),
        what,
        error,
    };
    let f = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    f.take(MAX_PEM_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_PEM_BYTES {
        return Err(pem_error(
            path,
            if what == "certificate" {
                "a PEM certificate chain"
            } else {
                "a PEM private key"
            },
            format!("a file over {MAX_PEM_BYTES} bytes"),
        ));
    }
    Ok(bytes)
}

/// rustls's `ring` crypto provider (TLS 1.3 and 1.2 suites, X25519 and NIST key exchange).
/// rustls 0.23.48 deprecates it because *ring* has no post-quantum key exchange (rustls's
/// aws-lc-rs provider has, at the cost of a C and CMake build); the key exchange stays classical.
#[allow(deprecated)]
pub fn ring_provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// SHA-256 of `der`, `AB:CD:…`.
pub fn fingerprint_sha256(der: &[u8]) -> String {
    let d = ring::digest::digest(&ring::digest::SHA256, der);
    d.as_ref()
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(":")
}

impl TlsIdentity {
    /// From a PEM certificate chain (end-entity certificate first) and a PEM private key
    /// (PKCS#8, PKCS#1 RSA or SEC1 EC). Fails naming the file and what it should hold when a
    /// file cannot be read, holds no certificate (or no private key), or when the key does not
    /// belong to the certificate.
    pub fn from_pem_files(cert: &Path, key: &Path) -> Result<Self, StreamError> {
        let c = read_pem_file(cert, "certificate")?;
        let k = read_pem_file(key, "private key")?;
        Self::from_pem(&c, cert, &k, key)
    }

    /// As [`Self::from_pem_files`], from the files' bytes (`cert_path`, `key_path` name them in
    /// the messages).
    pub fn from_pem(
        cert_pem: &[u8],
        cert_path: &Path,
        key_pem: &[u8],
        key_path: &Path,
    ) -> Result<Self, StreamError> {
        const CERT: &str = "a PEM certificate chain (-----BEGIN CERTIFICATE-----)";
        const KEY: &str =
            "a PEM private key (-----BEGIN PRIVATE KEY-----, RSA PRIVATE KEY or EC PRIVATE KEY)";
        let cs = sections(cert_pem, cert_path, CERT)?;
        let chain: Vec<CertificateDer<'static>> = cs
            .iter()
            .filter(|(k, _)| *k == SectionKind::Certificate)
            .map(|(_, d)| CertificateDer::from(d.clone()))
            .collect();
        if chain.is_empty() {
            return Err(pem_error(cert_path, CERT, found(&cs)));
        }
        let ks = sections(key_pem, key_path, KEY)?;
        let key = ks
            .iter()
            .find_map(|(k, d)| PrivateKeyDer::from_pem(*k, d.clone()))
            .ok_or_else(|| pem_error(key_path, KEY, found(&ks)))?;
        let fingerprint = fingerprint_sha256(&chain[0]);
        let pem = pem_of_cert(&chain[0]);
        Self::build(chain, key, cert_path, key_path).map(|config| Self {
            config,
            fingerprint_sha256: fingerprint,
            cert_pem: pem,
            names: Vec::new(),
        })
    }

    /// A fresh self-signed certificate (ECDSA P-256, valid from yesterday for
    /// [`SELF_SIGNED_DAYS`], for TLS servers) for `names`: DNS names and IP addresses (see
    /// [`self_signed_names`]).
    pub fn self_signed(names: &[String]) -> Result<Self, StreamError> {
        let tls = |e: rcgen::Error| StreamError::Tls(format!("cannot make a certificate: {e}"));
        let mut params = rcgen::CertificateParams::new(names.to_vec()).map_err(tls)?;
        let mut dn = rcgen::DistinguishedName::new();
        dn.push(
            rcgen::DnType::CommonName,
            format!(
                "fringecast self-signed ({})",
                names.first().map(String::as_str).unwrap_or("localhost")
            ),
        );
        params.distinguished_name = dn;
        params.extended_key_usages = vec![rcgen::ExtendedKeyUsagePurpose::ServerAuth];
        let today = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| (d.as_secs() / 86_400) as i64)
            .unwrap_or(0);
        let ymd = |days: i64| {
            let (y, m, d) = civil_from_days(days);
            rcgen::date_time_ymd(y, m, d)
        };
        params.not_before = ymd(today - 1);
        params.not_after = ymd(today - 1 + SELF_SIGNED_DAYS);
        let key = rcgen::KeyPair::generate_for(&rcgen::PKCS_ECDSA_P256_SHA256).map_err(tls)?;
        let cert = params.self_signed(&key).map_err(tls)?;
        let der = cert.der().clone();
        let key_der = PrivateKeyDer::try_from(key.serialize_der())
            .map_err(|e| StreamError::Tls(format!("the generated key: {e}")))?;
        let here = Path::new("(self-signed)");
        let config = Self::build(vec![der.clone()], key_der, here, here)?;
        Ok(Self {
            config,
            fingerprint_sha256: fingerprint_sha256(&der),
            cert_pem: cert.pem(),
            names: names.to_vec(),
        })
    }

    /// [`Self::self_signed`] for [`self_signed_names`] of `listen`.
    pub fn from_self_signed(listen: Option<SocketAddr>) -> Result<Self, StreamError> {
        Self::self_signed(&self_signed_names(listen))
    }

    fn build(
        chain: Vec<CertificateDer<'static>>,
        key: PrivateKeyDer<'static>,
        cert_path: &Path,
        key_path: &Path,
    ) -> Result<Arc<rustls::ServerConfig>, StreamError> {
        let mut cfg = rustls::ServerConfig::builder_with_provider(ring_provider())
            .with_safe_default_protocol_versions()
            .map_err(|e| StreamError::Tls(e.to_string()))?
            .with_no_client_auth()
            .with_single_cert(chain, key)
            .map_err(|e| match e {
                rustls::Error::InconsistentKeys(_) => StreamError::TlsKeyMismatch {
                    cert: cert_path.to_path_buf(),
                    key: key_path.to_path_buf(),
                },
                e => StreamError::TlsPem {
                    path: key_path.to_path_buf(),
                    expected: "a private key that rustls can use (RSA, ECDSA P-256/P-384 or Ed25519) for the certificate",
                    found: e.to_string(),
                },
            })?;
        cfg.alpn_protocols = vec![b"http/1.1".to_vec()];
        Ok(Arc::new(cfg))
    }

    /// The rustls server configuration.
    pub fn server_config(&self) -> Arc<rustls::ServerConfig> {
        self.config.clone()
    }
}

fn pem_of_cert(der: &[u8]) -> String {
    // Base64 (standard alphabet, padded) in 64-column lines.
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut b64 = String::new();
    for c in der.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for i in 0..4 {
            if i <= c.len() {
                b64.push(A[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                b64.push('=');
            }
        }
    }
    let mut s = String::from("-----BEGIN CERTIFICATE-----\n");
    for line in b64.as_bytes().chunks(64) {
        s.push_str(&String::from_utf8_lossy(line));
        s.push('\n');
    }
    s.push_str("-----END CERTIFICATE-----\n");
    s
}

/// (year, month, day) of a day count since 1970-01-01 (Howard Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i32, u8, u8) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y as i32, m, d)
}

/// The names a self-signed certificate for a server listening on `listen` covers: the host
/// name (and `NAME.local`, how phones reach a LAN host by mDNS), `localhost`, 127.0.0.1, ::1,
/// and the listening address, or every interface's address when it listens on all of them
/// (0.0.0.0 or ::).
pub fn self_signed_names(listen: Option<SocketAddr>) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    let mut add = |n: String| {
        if !n.is_empty() && !names.contains(&n) {
            names.push(n);
        }
    };
    if let Some(h) = host_name() {
        if !h.contains('.') && h != "localhost" {
            add(format!("{h}.local"));
        }
        add(h);
    }
    add("localhost".into());
    let mut ips: Vec<IpAddr> = vec![Ipv4Addr::LOCALHOST.into(), Ipv6Addr::LOCALHOST.into()];
    match listen.map(|a| a.ip()) {
        Some(ip) if ip.is_unspecified() => {
            if let Ok(ifs) = if_addrs::get_if_addrs() {
                ips.extend(ifs.iter().map(|i| i.ip()).filter(
                    |ip| !matches!(ip, IpAddr::V6(v6) if (v6.segments()[0] & 0xffc0) == 0xfe80),
                ));
            }
        }
        Some(ip) => ips.push(ip),
        None => {}
    }
    for ip in ips {
        add(ip.to_string());
    }
    names
}

/// This machine's host name (Linux: the kernel's), when it is a valid DNS name.
fn host_name() -> Option<String> {
    let s = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .ok()?;
    let h = s.trim().to_ascii_lowercase();
    let ok = !h.is_empty()
        && h.len() <= 253
        && h.split('.').all(|l| {
            !l.is_empty()
                && l.len() <= 63
                && l.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-')
                && !l.starts_with('-')
                && !l.ends_with('-')
        });
    ok.then_some(h)
}

/// A listener of finished TLS connections: a task accepts TCP connections, sets their send
/// buffer, and runs each handshake in its own task (so that a slow or silent client holds up
/// no one else); failed handshakes are logged and dropped.
#[derive(Debug)]
pub struct TlsListener {
    rx: mpsc::Receiver<(TlsStream<TcpStream>, SocketAddr)>,
    local: SocketAddr,
}

impl TlsListener {
    /// Start accepting on `listener` (must be called within a tokio runtime). The accepting
    /// task ends when the `TlsListener` is dropped.
    pub fn new(
        listener: TcpListener,
        identity: &TlsIdentity,
        send_buffer: Option<usize>,
    ) -> std::io::Result<Self> {
        let local = listener.local_addr()?;
        let acceptor = TlsAcceptor::from(identity.server_config());
        let (tx, rx) = mpsc::channel(64);
        tokio::spawn(async move {
            loop {
                let (tcp, peer) = tokio::select! {
                    _ = tx.closed() => break,
                    r = listener.accept() => match r {
                        Ok(x) => x,
                        Err(e) => {
                            // Out of file descriptors and the like: wait, then go on.
                            tracing::warn!("accept: {e}");
                            tokio::time::sleep(Duration::from_millis(100)).await;
                            continue;
                        }
                    },
                };
                if let Some(n) = send_buffer {
                    if let Err(e) = socket2::SockRef::from(&tcp).set_send_buffer_size(n) {
                        tracing::warn!("cannot set the send buffer of a connection: {e}");
                    }
                }
                let _ = tcp.set_nodelay(true);
                let acceptor = acceptor.clone();
                let tx = tx.clone();
                tokio::spawn(async move {
                    match tokio::time::timeout(HANDSHAKE_TIMEOUT, acceptor.accept(tcp)).await {
                        Ok(Ok(tls)) => {
                            let _ = tx.send((tls, peer)).await;
                        }
                        Ok(Err(e)) => tracing::debug!("TLS handshake with {peer} failed: {e}"),
                        Err(_) => tracing::debug!("TLS handshake with {peer} timed out"),
                    }
                });
            }
        });
        Ok(Self { rx, local })
    }
}

impl axum::serve::Listener for TlsListener {
    type Io = TlsStream<TcpStream>;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        match self.rx.recv().await {
            Some(x) => x,
            // The accepting task has ended (it does not while this listener lives).
            None => std::future::pending().await,
        }
    }

    fn local_addr(&self) -> std::io::Result<Self::Addr> {
        Ok(self.local)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(59), (1970, 3, 1));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(civil_from_days(20_811), (2026, 12, 24));
    }

    #[test]
    fn pem_round_trip() {
        let id = TlsIdentity::self_signed(&["localhost".into(), "127.0.0.1".into()]).unwrap();
        let der: Vec<_> = CertificateDer::pem_slice_iter(id.cert_pem.as_bytes())
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(der.len(), 1);
        assert_eq!(fingerprint_sha256(&der[0]), id.fingerprint_sha256);
        assert_eq!(pem_of_cert(&der[0]), id.cert_pem.replace("\r\n", "\n"));
    }

    #[test]
    fn names_cover_loopback_and_the_bound_address() {
        let n = self_signed_names(Some("192.168.7.9:8443".parse().unwrap()));
        for want in ["localhost", "127.0.0.1", "::1", "192.168.7.9"] {
            assert!(n.iter().any(|x| x == want), "{want} missing from {n:?}");
        }
        let all = self_signed_names(Some("0.0.0.0:0".parse().unwrap()));
        assert!(all.iter().any(|x| x == "127.0.0.1"));
        assert!(!all.iter().any(|x| x == "0.0.0.0"));
    }
}
