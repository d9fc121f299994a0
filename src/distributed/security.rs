//! Who may talk on the wire, with zenoh's own mechanisms (no cryptography of ours):
//!
//! - **mTLS** on every link (QUIC, TLS 1.3, configured with `transport/link/tls`): each process
//!   presents the certificate of its identity (a module's name, [`WORLD`], [`OPERATOR`]) signed
//!   by the fleet's CA, and accepts only peers whose certificate the same CA signed
//!   (`enable_mtls`); nothing else is accepted (`transport/link/protocols: ["quic"]`). A peer
//!   without a certificate gets no session.
//! - **Access control** by certificate common name (`access_control`, default deny, applied by
//!   the world, the fleet's router, to what arrives from each node and the operator): the world
//!   itself publishes the measurements (and the stop) on `*/meas` and its liveliness token;
//!   node `m` only its own
//!   `cmd`, `trace`, liveliness token and the node-to-node keys that name it as the sender
//!   (`*/msg/m`, `*/state/m`); the operator only `*/op`. Subscriptions likewise: the world to
//!   `*/cmd` and `*/trace`, node `m` to what is addressed to it (`m/meas`, `m/op`, `m/msg/*`,
//!   `m/state/*`), and everyone to the liveliness tokens `*/alive`.
//! - **Bounded frames**: zenoh reassembles no message larger than [`MAX_MESSAGE_BYTES`].
//!
//! The world is the fleet's router: nodes and the operator console connect only to it (they
//! listen on nothing) and accept only what comes from the certificate `world`
//! ([`client_acl_json5`]); the world's access control ([`acl_json5`]) checks every sender.
//!
//! Keys come from [`super::keys`] (`flotilla keys init`). [`Security::Insecure`] is plain TCP
//! with none of this (the plausibility checks of [`super::guard`] still apply); the CLI asks
//! for it explicitly (`--insecure`) and warns.

use std::path::{Path, PathBuf};

use super::DistError;
use super::wire::{OPERATOR, WORLD};

/// Largest message zenoh reassembles on a link (bytes): every payload cap of
/// [`super::wire::max_payload`] is far below it.
pub const MAX_MESSAGE_BYTES: usize = 1 << 20;

/// How a process secures its links.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Security {
    /// Plain TCP: anyone who reaches an endpoint can publish.
    Insecure,
    /// mTLS with the fleet's key folder (`flotilla keys init`) and access control by
    /// certificate common name.
    Mtls {
        /// The key folder: `ca.pem` and `<identity>.pem` / `<identity>.key`.
        keys: PathBuf,
    },
}

/// The files of one identity in a key folder.
#[derive(Clone, Debug)]
pub struct IdentityFiles {
    /// The fleet CA's certificate.
    pub ca: PathBuf,
    /// This identity's certificate.
    pub cert: PathBuf,
    /// This identity's private key.
    pub key: PathBuf,
}

/// The files of `identity` in key folder `keys`; an error names the one missing.
pub fn identity_files(keys: &Path, identity: &str) -> Result<IdentityFiles, DistError> {
    let f = IdentityFiles {
        ca: keys.join("ca.pem"),
        cert: keys.join(format!("{identity}.pem")),
        key: keys.join(format!("{identity}.key")),
    };
    for p in [&f.ca, &f.cert, &f.key] {
        if !p.is_file() {
            return Err(DistError::Security(format!(
                "{}: missing (make the fleet's keys with `flotilla keys init {} SCENARIO`)",
                p.display(),
                keys.display()
            )));
        }
    }
    Ok(f)
}

fn json_str(s: &str) -> String {
    format!("{s:?}")
}

fn list(v: &[String]) -> String {
    format!(
        "[{}]",
        v.iter().map(|s| json_str(s)).collect::<Vec<_>>().join(",")
    )
}

/// The zenoh `access_control` section (JSON5) for fleet `fleet` with modules `modules`.
pub fn acl_json5(fleet: &str, modules: &[String]) -> String {
    let p = format!("flotilla/{fleet}");
    let mut acl = Acl::default();
    let mut everyone: Vec<String> = modules.to_vec();
    everyone.push(WORLD.into());
    everyone.push(OPERATOR.into());
    acl.everyone(&p, &everyone);
    acl.world(&p);
    acl.operator(&p);
    for (i, m) in modules.iter().enumerate() {
        acl.node(&p, i, m);
    }
    format!(
        "{{enabled:true,default_permission:\"deny\",rules:[{}],subjects:[{}],policies:[{}]}}",
        acl.rules.join(","),
        acl.subjects.join(","),
        acl.policies.join(",")
    )
}

/// The world's access control being written: its rules, subjects and policies (JSON5
/// objects, in order).
#[derive(Default)]
struct Acl {
    rules: Vec<String>,
    subjects: Vec<String>,
    policies: Vec<String>,
}

impl Acl {
    /// Allow `messages` on `keys` in direction `flow`, as rule `id`.
    fn rule(&mut self, id: &str, messages: &[&str], flow: &str, keys: &[String]) {
        self.rules.push(format!(
            "{{id:{},messages:[{}],flows:[{}],permission:\"allow\",key_exprs:{}}}",
            json_str(id),
            messages
                .iter()
                .map(|m| json_str(m))
                .collect::<Vec<_>>()
                .join(","),
            json_str(flow),
            list(keys)
        ));
    }

    /// Subject `id`: the certificates named `cns`.
    fn subject(&mut self, id: &str, cns: &[String]) {
        self.subjects.push(format!(
            "{{id:{},cert_common_names:{}}}",
            json_str(id),
            list(cns)
        ));
    }

    /// `rules` apply to `subjects`.
    fn policy(&mut self, rules: &[&str], subjects: &[&str]) {
        self.policies.push(format!(
            "{{rules:[{}],subjects:[{}]}}",
            rules
                .iter()
                .map(|r| json_str(r))
                .collect::<Vec<_>>()
                .join(","),
            subjects
                .iter()
                .map(|s| json_str(s))
                .collect::<Vec<_>>()
                .join(",")
        ));
    }

    /// Everyone (prefix `p`): egress unfiltered, and `everyone` may watch the liveliness tokens.
    fn everyone(&mut self, p: &str, everyone: &[String]) {
        // what we send is not filtered (the peers filter what they receive from us)
        self.rule(
            "egress",
            &[
                "put",
                "delete",
                "declare_subscriber",
                "query",
                "reply",
                "declare_queryable",
                "liveliness_token",
                "liveliness_query",
                "declare_liveliness_subscriber",
            ],
            "egress",
            &["**".into()],
        );
        self.subjects.push("{id:\"anyone\"}".to_string());
        self.policy(&["egress"], &["anyone"]);
        // every identity may watch the fleet's liveliness tokens
        self.rule(
            "watch",
            &["declare_liveliness_subscriber"],
            "ingress",
            &[format!("{p}/*/alive")],
        );
        self.subject("fleet", everyone);
        self.policy(&["watch"], &["fleet"]);
    }

    /// The world (prefix `p`): subscribes to the commands and traces, puts the measurements
    /// (and stop), holds its token.
    fn world(&mut self, p: &str) {
        self.rule(
            "world_sub",
            &["declare_subscriber"],
            "ingress",
            &[format!("{p}/*/cmd"), format!("{p}/*/trace")],
        );
        self.rule("world_put", &["put"], "ingress", &[format!("{p}/*/meas")]);
        self.rule(
            "world_token",
            &["liveliness_token"],
            "ingress",
            &[format!("{p}/{WORLD}/alive")],
        );
        self.subject("id_world", &[WORLD.into()]);
        self.policy(&["world_put", "world_token", "world_sub"], &["id_world"]);
    }

    /// The operator console (prefix `p`): operator commands.
    fn operator(&mut self, p: &str) {
        self.rule("operator_put", &["put"], "ingress", &[format!("{p}/*/op")]);
        self.subject("id_operator", &[OPERATOR.into()]);
        self.policy(&["operator_put"], &["id_operator"]);
    }

    /// Node `i`, module `m` (prefix `p`): its own keys, node-to-node keys naming it as the
    /// sender, and what is addressed to it.
    fn node(&mut self, p: &str, i: usize, m: &String) {
        let put = format!("put_{i}");
        let token = format!("token_{i}");
        let sid = format!("id_{i}");
        self.rule(
            &put,
            &["put"],
            "ingress",
            &[
                format!("{p}/{m}/cmd"),
                format!("{p}/{m}/trace"),
                format!("{p}/*/msg/{m}"),
                format!("{p}/*/state/{m}"),
            ],
        );
        self.rule(
            &token,
            &["liveliness_token"],
            "ingress",
            &[format!("{p}/{m}/alive")],
        );
        // what is addressed to it
        let sub = format!("sub_{i}");
        self.rule(
            &sub,
            &["declare_subscriber"],
            "ingress",
            &[
                format!("{p}/{m}/meas"),
                format!("{p}/{m}/op"),
                format!("{p}/{m}/msg/*"),
                format!("{p}/{m}/state/*"),
            ],
        );
        self.subject(&sid, std::slice::from_ref(m));
        self.policy(&[&put, &token, &sub], &[&sid]);
    }
}

/// The `access_control` section of a node or the operator console: they connect only to the
/// world (the fleet's router, which checks every sender's keys), so they accept what comes
/// from the certificate `world` and nothing else.
pub fn client_acl_json5(fleet: &str) -> String {
    format!(
        "{{enabled:true,default_permission:\"deny\",rules:[{{id:\"egress\",messages:[\"put\",\"delete\",\"declare_subscriber\",\"query\",\"reply\",\"declare_queryable\",\"liveliness_token\",\"liveliness_query\",\"declare_liveliness_subscriber\"],flows:[\"egress\"],permission:\"allow\",key_exprs:[\"**\"]}},{{id:\"from_world\",messages:[\"put\",\"declare_subscriber\",\"liveliness_token\",\"declare_liveliness_subscriber\",\"liveliness_query\"],flows:[\"ingress\"],permission:\"allow\",key_exprs:[{}]}}],subjects:[{{id:\"anyone\"}},{{id:\"world\",cert_common_names:[{}]}}],policies:[{{rules:[\"egress\"],subjects:[\"anyone\"]}},{{rules:[\"from_world\"],subjects:[\"world\"]}}]}}",
        json_str(&format!("flotilla/{fleet}/**")),
        json_str(WORLD)
    )
}

/// Apply `security` for `identity` of fleet `fleet` (modules `modules`) to a zenoh config.
pub fn apply(
    c: &mut zenoh::Config,
    security: &Security,
    fleet: &str,
    identity: &str,
    modules: &[String],
) -> Result<(), DistError> {
    c.insert_json5(
        "transport/link/rx/max_message_size",
        &MAX_MESSAGE_BYTES.to_string(),
    )?;
    let Security::Mtls { keys } = security else {
        return Ok(());
    };
    let f = identity_files(keys, identity)?;
    let path = |p: &Path| -> Result<String, DistError> {
        let s = p
            .to_str()
            .ok_or_else(|| DistError::Security(format!("{}: not a UTF-8 path", p.display())))?;
        Ok(json_str(s))
    };
    // QUIC (TLS 1.3 inside quinn), not zenoh's TLS-over-TCP link: zenoh-link-tls 1.10 reads and
    // writes one rustls stream from two tasks at once, and a write that meets a read in
    // `process_new_packets` fails with "handshake not complete" and closes the link (measured:
    // the station's link to the world closed within 2 s of a lock-step Fig 9 run). The QUIC link
    // takes the same `transport/link/tls` settings.
    c.insert_json5("transport/link/protocols", "[\"quic\"]")?;
    c.insert_json5("transport/link/tls/root_ca_certificate", &path(&f.ca)?)?;
    c.insert_json5("transport/link/tls/listen_certificate", &path(&f.cert)?)?;
    c.insert_json5("transport/link/tls/listen_private_key", &path(&f.key)?)?;
    c.insert_json5("transport/link/tls/connect_certificate", &path(&f.cert)?)?;
    c.insert_json5("transport/link/tls/connect_private_key", &path(&f.key)?)?;
    c.insert_json5("transport/link/tls/enable_mtls", "true")?;
    // identities are certificate common names checked by the access control, not host names:
    // a vessel's certificate is not tied to an address
    c.insert_json5("transport/link/tls/verify_name_on_connect", "false")?;
    let acl = if identity == WORLD {
        acl_json5(fleet, modules)
    } else {
        client_acl_json5(fleet)
    };
    c.insert_json5("access_control", &acl)?;
    Ok(())
}

/// Check that every endpoint suits `security` (`quic/` with mTLS, `tcp/` without).
pub fn check_endpoints(security: &Security, endpoints: &[String]) -> Result<(), DistError> {
    let want = match security {
        Security::Insecure => "tcp/",
        Security::Mtls { .. } => "quic/",
    };
    for e in endpoints {
        if !e.starts_with(want) {
            return Err(DistError::Security(format!(
                "endpoint '{e}': {} (use {want}HOST:PORT)",
                match security {
                    Security::Insecure => "--insecure runs plain TCP",
                    Security::Mtls { .. } =>
                        "a secured fleet listens and connects over QUIC (mTLS) only",
                }
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_acl_is_zenoh_config_and_binds_each_key_to_one_identity() {
        let mods = vec!["m1".to_string(), "m2".to_string()];
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl_json5("f", &mods))
            .expect("zenoh accepts the generated access_control section");
        c.insert_json5("access_control", &client_acl_json5("f"))
            .expect("zenoh accepts the clients' access_control section");
        let text = acl_json5("f", &mods);
        assert!(text.contains(r#"key_exprs:["flotilla/f/m1/cmd","flotilla/f/m1/trace","flotilla/f/*/msg/m1","flotilla/f/*/state/m1"]"#));
        assert!(text.contains(r#"{id:"id_1",cert_common_names:["m2"]}"#));
        assert!(text.contains(r#"key_exprs:["flotilla/f/*/meas"]"#));
        assert!(text.contains("default_permission:\"deny\""));
    }

    #[test]
    fn endpoints_must_match_the_security() {
        let m = Security::Mtls {
            keys: PathBuf::from("k"),
        };
        assert!(check_endpoints(&m, &["quic/127.0.0.1:1".into()]).is_ok());
        assert!(check_endpoints(&m, &["tcp/127.0.0.1:1".into()]).is_err());
        assert!(check_endpoints(&Security::Insecure, &["quic/127.0.0.1:1".into()]).is_err());
    }
}
