//! HTTPS (`http.tls`): the server certificate chain and key from PEM files, optionally a CA
//! whose client certificates are required (mTLS, for operator stations), and a reload of all
//! three on SIGHUP. A reload that fails keeps the certificate in use and logs why; the
//! control loop never notices either way. rustls with its ring provider (the only one built
//! in, as for reqwest and Zenoh), HTTP/1.1 by ALPN.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rustls::RootCertStore;
use rustls::server::WebPkiClientVerifier;
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};
use tokio::sync::watch;
use tokio_rustls::TlsAcceptor;

use crate::config::TlsConfig;

/// What is wrong with a certificate, a key or a client CA, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    /// A PEM file could not be read or holds nothing of the kind.
    #[error("{field} {path}: {problem}")]
    File {
        /// The config field (`http.tls.cert`, …).
        field: &'static str,
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// The files read but do not make a TLS server (a key that does not match, …).
    #[error("http.tls: {0}")]
    Config(String),
}

fn certificates(
    field: &'static str,
    path: &Path,
) -> Result<Vec<CertificateDer<'static>>, TlsError> {
    let problem = |problem: String| TlsError::File { field, path: path.to_owned(), problem };
    let certs = CertificateDer::pem_file_iter(path)
        .and_then(|certs| certs.collect::<Result<Vec<_>, _>>())
        .map_err(|e| problem(e.to_string()))?;
    if certs.is_empty() {
        return Err(problem("holds no PEM certificate".into()));
    }
    Ok(certs)
}

/// Reads `config`'s files into a TLS acceptor.
pub fn load(config: &TlsConfig) -> Result<TlsAcceptor, TlsError> {
    let chain = certificates("http.tls.cert", &config.cert)?;
    let key = PrivateKeyDer::from_pem_file(&config.key).map_err(|e| TlsError::File {
        field: "http.tls.key",
        path: config.key.clone(),
        problem: e.to_string(),
    })?;
    let builder = rustls::ServerConfig::builder();
    let builder = match &config.client_ca {
        None => builder.with_no_client_auth(),
        Some(ca) => {
            let mut roots = RootCertStore::empty();
            for cert in certificates("http.tls.client_ca", ca)? {
                roots.add(cert).map_err(|e| TlsError::File {
                    field: "http.tls.client_ca",
                    path: ca.clone(),
                    problem: e.to_string(),
                })?;
            }
            let verifier = WebPkiClientVerifier::builder(roots.into())
                .build()
                .map_err(|e| TlsError::Config(e.to_string()))?;
            builder.with_client_cert_verifier(verifier)
        }
    };
    let mut server = builder
        .with_single_cert(chain, key)
        .map_err(|e| TlsError::Config(format!("the certificate and key: {e}")))?;
    server.alpn_protocols = vec![b"http/1.1".to_vec()];
    Ok(TlsAcceptor::from(Arc::new(server)))
}

/// The acceptor of `config`, reloaded from its files on every SIGHUP.
pub fn reloading(config: TlsConfig) -> Result<watch::Receiver<TlsAcceptor>, TlsError> {
    let (tx, rx) = watch::channel(load(&config)?);
    let mut hangups = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())
        .map_err(|e| TlsError::Config(format!("listening for SIGHUP: {e}")))?;
    tokio::spawn(async move {
        while hangups.recv().await.is_some() {
            match load(&config) {
                Ok(acceptor) => {
                    tracing::info!(cert = %config.cert.display(), "SIGHUP: TLS certificate reloaded");
                    if tx.send(acceptor).is_err() {
                        break;
                    }
                }
                Err(e) => {
                    tracing::error!(error = %e, "SIGHUP: TLS reload failed, the old certificate stays")
                }
            }
        }
    });
    Ok(rx)
}
