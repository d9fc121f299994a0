//! A fleet's keys (`flotilla keys init DIR SCENARIO`): a CA of its own and one certificate per
//! identity (each module, [`WORLD`], [`OPERATOR`]), the identity as the certificate's common
//! name, made with rcgen (ECDSA P-256, ring). The folder is created owner-only (0700) and every
//! file in it too (0600); `ca.key` signs, keep it off the vessels.
//!
//! Layout: `ca.pem`, `ca.key`, and `<identity>.pem` / `<identity>.key` for each identity.
//! Certificates are valid from the day before they are made for [`VALIDITY_DAYS`] days.

use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::Path;

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

use super::DistError;
use super::wire::{OPERATOR, WORLD, check_name};

/// How long a certificate is valid (days).
pub const VALIDITY_DAYS: i64 = 365;

fn err(what: &str, e: impl std::fmt::Display) -> DistError {
    DistError::Security(format!("{what}: {e}"))
}

fn write_private(path: &Path, text: &str) -> Result<(), DistError> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(|e| err(&path.display().to_string(), e))?;
    f.write_all(text.as_bytes())
        .map_err(|e| err(&path.display().to_string(), e))?;
    Ok(())
}

/// The identities of a fleet with modules `modules`: the modules, the world, the operator.
pub fn identities(modules: &[String]) -> Vec<String> {
    let mut v = modules.to_vec();
    v.push(WORLD.into());
    v.push(OPERATOR.into());
    v
}

/// Make the keys of fleet `fleet` (modules `modules`) in `dir`, which must not exist or be
/// empty. Returns the identities written.
pub fn init(dir: &Path, fleet: &str, modules: &[String]) -> Result<Vec<String>, DistError> {
    for m in modules {
        check_name(m).map_err(|e| err("module name", e))?;
    }
    if dir.exists() {
        let empty = std::fs::read_dir(dir)
            .map_err(|e| err(&dir.display().to_string(), e))?
            .next()
            .is_none();
        if !empty {
            return Err(DistError::Security(format!(
                "{}: exists and is not empty (keys are never overwritten; make a new folder to rotate them)",
                dir.display()
            )));
        }
    } else {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(|e| err(&dir.display().to_string(), e))?;
    }
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
        .map_err(|e| err(&dir.display().to_string(), e))?;
    let now = time::OffsetDateTime::now_utc();
    let from = now - time::Duration::days(1);
    let until = now + time::Duration::days(VALIDITY_DAYS);

    let ca_key = KeyPair::generate().map_err(|e| err("CA key", e))?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(|e| err("CA", e))?;
    ca.distinguished_name
        .push(DnType::CommonName, format!("flotilla fleet {fleet} CA"));
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    ca.not_before = from;
    ca.not_after = until;
    let ca_cert = ca.self_signed(&ca_key).map_err(|e| err("CA", e))?;
    write_private(&dir.join("ca.pem"), &ca_cert.pem())?;
    write_private(&dir.join("ca.key"), &ca_key.serialize_pem())?;
    let issuer = Issuer::new(ca, ca_key);

    let ids = identities(modules);
    for id in &ids {
        let key = KeyPair::generate().map_err(|e| err(id, e))?;
        // the name is in the common name (what the access control checks) and as a DNS name
        let mut p = CertificateParams::new(vec![id.clone()]).map_err(|e| err(id, e))?;
        p.distinguished_name.push(DnType::CommonName, id.clone());
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        p.not_before = from;
        p.not_after = until;
        let cert = p.signed_by(&key, &issuer).map_err(|e| err(id, e))?;
        write_private(&dir.join(format!("{id}.pem")), &cert.pem())?;
        write_private(&dir.join(format!("{id}.key")), &key.serialize_pem())?;
    }
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_owner_only_and_never_overwritten() {
        let d = std::env::temp_dir().join(format!("flotilla-keys-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let ids = init(&d, "f", &["m1".into(), "m2".into()]).unwrap();
        assert_eq!(ids, ["m1", "m2", WORLD, OPERATOR]);
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&d), 0o700);
        for id in ids.iter().map(String::as_str).chain(["ca"]) {
            for ext in ["pem", "key"] {
                let f = d.join(format!("{id}.{ext}"));
                assert_eq!(mode(&f), 0o600, "{}", f.display());
            }
        }
        assert!(
            std::fs::read_to_string(d.join("m1.pem"))
                .unwrap()
                .contains("BEGIN CERTIFICATE")
        );
        assert!(init(&d, "f", &["m1".into()]).is_err(), "overwrote keys");
        assert!(init(&d.join("x"), "f", &["world".into()]).is_err());
        let _ = std::fs::remove_dir_all(&d);
    }
}
