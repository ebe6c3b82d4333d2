//! Certificates for a mutual-TLS deployment (`--tls`): one CA per swarm, a server
//! certificate for the router and one client certificate per process whose common name is
//! its login (`agent-3`, `world`, ...). The router's ACL then names each subject by login
//! *and* by certificate, so a stolen password alone, or a stolen certificate alone, gets
//! nothing. TLS also gives the bus confidentiality and integrity, which usrpwd alone
//! does not.
//!
//! The CA's private key is used to sign and then dropped: nothing can be added to a
//! running swarm's trust without starting it again.

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr};

use anyhow::Context;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose,
    SanType,
};

use crate::acl::Role;

/// A certificate and its private key, PEM.
#[derive(Clone)]
pub struct Pem {
    pub cert: String,
    pub key: String,
}

/// The swarm's TLS material.
#[derive(Clone)]
pub struct Tls {
    pub ca_cert: String,
    pub router: Pem,
    pub clients: BTreeMap<Role, Pem>,
}

impl std::fmt::Debug for Tls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Tls {{ {} client certificates, keys redacted }}",
            self.clients.len()
        )
    }
}

/// Names the router's certificate is valid for: loopback for local swarms, `router` for the
/// compose service name, `localhost`.
const ROUTER_NAMES: [&str; 2] = ["localhost", "router"];

impl Tls {
    /// A fresh CA and certificates for `roles` (ECDSA P-256, valid from now for 30 days).
    pub fn generate<'a>(roles: impl IntoIterator<Item = &'a Role>) -> anyhow::Result<Tls> {
        let ca_key = KeyPair::generate().context("generating the CA key")?;
        let mut ca = CertificateParams::new(Vec::<String>::new())?;
        ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        ca.distinguished_name.push(DnType::CommonName, "skein swarm CA");
        ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::DigitalSignature];
        validity(&mut ca);
        let ca_cert = ca.self_signed(&ca_key).context("signing the CA certificate")?;

        let leaf = |cn: &str, names: &[&str], usage: ExtendedKeyUsagePurpose| -> anyhow::Result<Pem> {
            let key = KeyPair::generate()?;
            let mut p = CertificateParams::new(names.iter().map(|s| s.to_string()).collect::<Vec<_>>())?;
            p.distinguished_name.push(DnType::CommonName, cn);
            p.extended_key_usages = vec![usage];
            p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
            validity(&mut p);
            if cn == "router" {
                p.subject_alt_names
                    .push(SanType::IpAddress(IpAddr::V4(Ipv4Addr::LOCALHOST)));
            }
            let cert = p
                .signed_by(&key, &ca_cert, &ca_key)
                .with_context(|| format!("signing the certificate of {cn}"))?;
            Ok(Pem {
                cert: cert.pem(),
                key: key.serialize_pem(),
            })
        };
        let router = leaf("router", &ROUTER_NAMES, ExtendedKeyUsagePurpose::ServerAuth)?;
        let mut clients = BTreeMap::new();
        for role in roles {
            clients.insert(
                *role,
                leaf(&role.user(), &[], ExtendedKeyUsagePurpose::ClientAuth)?,
            );
        }
        Ok(Tls {
            ca_cert: ca_cert.pem(),
            router,
            clients,
        })
    }
}

fn validity(p: &mut CertificateParams) {
    let now = time::OffsetDateTime::now_utc();
    // A little slack for clocks that disagree by a minute.
    p.not_before = now - time::Duration::minutes(5);
    p.not_after = now + time::Duration::days(30);
}
