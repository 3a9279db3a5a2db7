//! The secure lab profile: mutual TLS and Zenoh access control.
//!
//! A lab that spreads the stack over machines gets, with this profile, a
//! network on which only machines holding a certificate of the lab's own
//! CA can connect to the robot node, and on which only named machines may
//! move the arms:
//!
//! * **Mutual TLS over QUIC** (`quic/` endpoints: TLS 1.3, `enable_mtls`):
//!   the node presents a certificate for the host names and addresses
//!   clients dial, every client presents its own; a connection without a
//!   certificate of the lab CA, or with an expired one, fails its
//!   handshake. Links close when a certificate expires
//!   (`close_link_on_expiration`). QUIC and not Zenoh's `tls/` link: in
//!   zenoh 1.10 that link reads and writes one rustls stream from two tasks
//!   at once (eclipse-zenoh/zenoh#2557), which crashed the node and its
//!   clients with SIGSEGV here; it is not compiled in.
//! * **Access control** on the node (the router every client goes
//!   through), subjects by certificate common name, **default deny**:
//!   every member of the roster may subscribe and query under `openarm/**`
//!   and receive everything; puts are allowed per [`Role`] only (the
//!   operator role on `mode/request`, `policy/task`, `collector/control`;
//!   the policy role on `arm/*/command`, …). A put a subject may not make
//!   is dropped by the node's Zenoh router before any subscriber of the
//!   node sees it.
//!
//! ## Files
//! [`Lab`] manages a lab directory (keep it on an offline admin machine):
//!
//! ```text
//! LAB/ca/ca.pem, LAB/ca/ca.key.pem   the lab CA (the key signs every certificate)
//! LAB/roster.toml                    who holds which certificate, in which role
//! LAB/<name>/                        one machine's identity: copy it to that machine
//!     ca.pem cert.pem key.pem identity.toml
//! LAB/node/access.toml               (node only) the roster's active members, read
//!                                    by the node at start to build its access rules
//! ```
//!
//! Zenoh 1.10's TLS link checks no revocation lists: [`Lab::revoke`]
//! removes the name from the node's `access.toml`, after which the node
//! denies that common name everything (it may still complete a handshake,
//! but can neither subscribe, query nor put). Copy the new `access.toml`
//! to the robot PC and restart the node.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use serde::{Deserialize, Serialize};

use crate::{DEFAULT_NODE_ENDPOINT, TransportError, insert, json_list};

/// The lab CA certificate, in every identity directory.
pub const CA_FILE: &str = "ca.pem";
/// A machine's certificate.
pub const CERT_FILE: &str = "cert.pem";
/// A machine's private key.
pub const KEY_FILE: &str = "key.pem";
/// A machine's name and role.
pub const IDENTITY_FILE: &str = "identity.toml";
/// The node's access list (the roster's active members).
pub const ACCESS_FILE: &str = "access.toml";
/// The lab's roster.
pub const ROSTER_FILE: &str = "roster.toml";
/// The identity name of the robot node.
pub const NODE_NAME: &str = "node";

/// What can go wrong with the secure profile's files.
#[derive(Debug, thiserror::Error)]
pub enum SecureError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// A file of the profile is missing.
    #[error("{path} is missing: {fix}")]
    Missing {
        /// The file.
        path: PathBuf,
        /// How to get it.
        fix: String,
    },
    /// A file does not parse.
    #[error("{path} is not valid: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A certificate is outside its validity.
    #[error(
        "the certificate {path} is not valid now (valid {not_before} to {not_after}): ask the lab admin for a new one (`openarm-node secure issue LAB NAME --role ROLE`)"
    )]
    NotValidNow {
        /// The certificate.
        path: PathBuf,
        /// Start of validity (RFC 3339).
        not_before: String,
        /// End of validity (RFC 3339).
        not_after: String,
    },
    /// An identity of another role was given.
    #[error("{dir} holds the identity `{name}` (role {role}), but {wanted} is needed here")]
    WrongRole {
        /// The identity directory.
        dir: PathBuf,
        /// Its name.
        name: String,
        /// Its role.
        role: Role,
        /// What the caller needs.
        wanted: String,
    },
    /// An endpoint that is not QUIC in the secure profile.
    #[error(
        "`{endpoint}` is not a QUIC endpoint: the secure profile talks mutual TLS over QUIC only (use quic/HOST:PORT, e.g. quic/192.168.1.10:7447; Zenoh's tls/ link is not built in, see eclipse-zenoh/zenoh#2557)"
    )]
    NotQuic {
        /// The endpoint.
        endpoint: String,
    },
    /// A member name that cannot be a certificate name.
    #[error("`{0}` is not a valid member name: use letters, digits, '_' or '-'")]
    BadName(String),
    /// The name is already on the roster.
    #[error("`{0}` is already on the roster: revoke it first, or choose another name")]
    Duplicate(String),
    /// The name is not on the roster.
    #[error("`{0}` is not an active member of the roster")]
    NoSuchMember(String),
    /// A role name that is not known.
    #[error("unknown role `{0}`: operator, policy, collector, camera or viewer")]
    UnknownRole(String),
    /// The lab directory already exists.
    #[error("{0} already holds a lab CA: choose another directory")]
    LabExists(PathBuf),
    /// Certificate generation failed.
    #[error("cannot make the certificate: {0}")]
    Certificate(#[from] rcgen::Error),
}

/// What a member of the lab may do besides reading.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The robot node (the router that enforces the rules).
    Node,
    /// The console, the CLI, a pedal: modes, tasks, recording control.
    Operator,
    /// The policy node: joint commands in autonomous mode, its telemetry.
    Policy,
    /// The recorder: its state and recording control.
    Collector,
    /// A camera process: its images, calibration, status and transforms.
    Camera,
    /// Reads everything, puts nothing.
    Viewer,
}

impl Role {
    /// Every role a client can hold.
    pub const CLIENTS: [Role; 5] = [
        Role::Operator,
        Role::Policy,
        Role::Collector,
        Role::Camera,
        Role::Viewer,
    ];

    /// The role's name.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Node => "node",
            Role::Operator => "operator",
            Role::Policy => "policy",
            Role::Collector => "collector",
            Role::Camera => "camera",
            Role::Viewer => "viewer",
        }
    }

    /// The keys this role may put on (any robot).
    pub fn put_keys(self) -> &'static [&'static str] {
        match self {
            Role::Node | Role::Viewer => &[],
            Role::Operator => &[
                "openarm/*/mode/request",
                "openarm/*/policy/task",
                "openarm/*/collector/control",
            ],
            Role::Policy => &[
                "openarm/*/arm/*/command",
                "openarm/*/policy/telemetry",
                "openarm/*/scene/state",
            ],
            Role::Collector => &["openarm/*/collector/state", "openarm/*/collector/control"],
            Role::Camera => &["openarm/*/camera/**"],
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Role {
    type Err = SecureError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Role::CLIENTS
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| SecureError::UnknownRole(s.to_owned()))
    }
}

/// `identity.toml`: who a machine is.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentityFile {
    /// The certificate's common name.
    pub name: String,
    /// The role.
    pub role: Role,
}

/// One member of the roster.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Member {
    /// The certificate's common name.
    pub name: String,
    /// The role.
    pub role: Role,
    /// End of the certificate's validity (RFC 3339).
    pub not_after: String,
    /// Revoked members stay on the roster, marked.
    #[serde(default)]
    pub revoked: bool,
}

/// `access.toml` (node) and the member list of `roster.toml`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccessList {
    /// Host names and addresses the node's certificate is valid for.
    #[serde(default)]
    pub node_hosts: Vec<String>,
    /// The members.
    #[serde(default)]
    pub member: Vec<Member>,
}

impl AccessList {
    /// The members that are not revoked.
    pub fn active(&self) -> impl Iterator<Item = &Member> {
        self.member.iter().filter(|m| !m.revoked)
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SecureError + '_ {
    move |source| SecureError::Io {
        path: path.to_owned(),
        source,
    }
}

fn read(path: &Path, fix: &str) -> Result<String, SecureError> {
    match std::fs::read_to_string(path) {
        Ok(s) => Ok(s),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(SecureError::Missing {
            path: path.to_owned(),
            fix: fix.to_owned(),
        }),
        Err(e) => Err(io(path)(e)),
    }
}

fn read_toml<T: serde::de::DeserializeOwned>(path: &Path, fix: &str) -> Result<T, SecureError> {
    toml::from_str(&read(path, fix)?).map_err(|e| SecureError::Parse {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

fn write(path: &Path, text: &str, private: bool) -> Result<(), SecureError> {
    // Written whole, then renamed: a crash never leaves half a file.
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).map_err(io(&tmp))?;
    #[cfg(unix)]
    if private {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o600)).map_err(io(&tmp))?;
    }
    #[cfg(not(unix))]
    let _ = private;
    std::fs::rename(&tmp, path).map_err(io(path))
}

fn write_toml<T: Serialize>(path: &Path, value: &T) -> Result<(), SecureError> {
    let text = toml::to_string(value).map_err(|e| SecureError::Parse {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    write(path, &text, false)
}

fn rfc3339(t: time::OffsetDateTime) -> String {
    t.format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_else(|_| t.to_string())
}

/// The validity of a certificate read from its PEM file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Validity {
    /// Start (UNIX seconds).
    pub not_before_unix_secs: i64,
    /// End (UNIX seconds).
    pub not_after_unix_secs: i64,
}

impl Validity {
    /// From now for `days` days.
    pub fn days_from_now(days: u32) -> Self {
        let now = unix_now_secs();
        Self {
            // A minute back: clocks of a lab's machines differ a little.
            not_before_unix_secs: now - 60,
            not_after_unix_secs: now + i64::from(days) * 86_400,
        }
    }

    /// Whether `unix_secs` lies inside.
    pub fn contains(&self, unix_secs: i64) -> bool {
        (self.not_before_unix_secs..=self.not_after_unix_secs).contains(&unix_secs)
    }

    fn date(unix_secs: i64) -> time::OffsetDateTime {
        time::OffsetDateTime::from_unix_timestamp(unix_secs).unwrap_or(time::OffsetDateTime::UNIX_EPOCH)
    }

    /// Start, RFC 3339.
    pub fn not_before(&self) -> String {
        rfc3339(Self::date(self.not_before_unix_secs))
    }

    /// End, RFC 3339.
    pub fn not_after(&self) -> String {
        rfc3339(Self::date(self.not_after_unix_secs))
    }
}

fn unix_now_secs() -> i64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_secs()).unwrap_or(i64::MAX))
}

/// The validity of the first certificate in a PEM file.
pub fn certificate_validity(path: &Path) -> Result<Validity, SecureError> {
    let text = read(path, "ask the lab admin for this machine's identity directory")?;
    let bad = |reason: String| SecureError::Parse {
        path: path.to_owned(),
        reason,
    };
    let (_, pem) = x509_parser::pem::parse_x509_pem(text.as_bytes()).map_err(|e| bad(format!("no PEM block: {e}")))?;
    let cert = pem
        .parse_x509()
        .map_err(|e| bad(format!("not an X.509 certificate: {e}")))?;
    let validity = cert.validity();
    Ok(Validity {
        not_before_unix_secs: validity.not_before.timestamp(),
        not_after_unix_secs: validity.not_after.timestamp(),
    })
}

/// A machine's identity directory, checked: the CA, its certificate and
/// key, and who it is.
#[derive(Clone, Debug)]
pub struct Identity {
    /// The directory.
    pub dir: PathBuf,
    /// The certificate's common name.
    pub name: String,
    /// Its role.
    pub role: Role,
    /// Its certificate's validity.
    pub validity: Validity,
}

impl Identity {
    /// Read and check `dir` (files present, certificate parses). An
    /// expired certificate loads (see [`Identity::check_valid_now`]): the
    /// node is what refuses it.
    pub fn load(dir: &Path) -> Result<Self, SecureError> {
        let fix = format!(
            "{} should be a machine's identity directory, made by `openarm-node secure init` / `issue`",
            dir.display()
        );
        let file: IdentityFile = read_toml(&dir.join(IDENTITY_FILE), &fix)?;
        read(&dir.join(CA_FILE), &fix)?;
        let key = read(&dir.join(KEY_FILE), &fix)?;
        rcgen::KeyPair::from_pem(&key).map_err(|e| SecureError::Parse {
            path: dir.join(KEY_FILE),
            reason: format!("not a private key: {e}"),
        })?;
        let validity = certificate_validity(&dir.join(CERT_FILE))?;
        Ok(Self {
            dir: dir.to_owned(),
            name: file.name,
            role: file.role,
            validity,
        })
    }

    /// A clear error if the certificate is not valid now.
    pub fn check_valid_now(&self) -> Result<(), SecureError> {
        if self.validity.contains(unix_now_secs()) {
            return Ok(());
        }
        Err(SecureError::NotValidNow {
            path: self.dir.join(CERT_FILE),
            not_before: self.validity.not_before(),
            not_after: self.validity.not_after(),
        })
    }

    fn file(&self, name: &str) -> String {
        // Zenoh wants the paths as JSON strings.
        self.dir.join(name).display().to_string()
    }

    /// The node's access list.
    pub fn access(&self) -> Result<AccessList, SecureError> {
        read_toml(
            &self.dir.join(ACCESS_FILE),
            "the node's identity directory holds access.toml: copy LAB/node/access.toml from the lab directory",
        )
    }
}

/// The default node endpoint in the secure profile.
pub const DEFAULT_SECURE_ENDPOINT: &str = "quic/127.0.0.1:7447";

fn quic_endpoint(endpoint: &str) -> Result<String, SecureError> {
    if endpoint == DEFAULT_NODE_ENDPOINT {
        // The zero-setup default, on QUIC.
        return Ok(DEFAULT_SECURE_ENDPOINT.to_owned());
    }
    if endpoint.starts_with("quic/") {
        Ok(endpoint.to_owned())
    } else {
        Err(SecureError::NotQuic {
            endpoint: endpoint.to_owned(),
        })
    }
}

fn quic_endpoints(endpoints: &[&str]) -> Result<Vec<String>, SecureError> {
    endpoints.iter().map(|e| quic_endpoint(e)).collect()
}

/// A JSON string of a path: quotes, backslashes and control characters
/// escaped as JSON does. (Rust's `{:?}` writes some characters, e.g. a
/// zero-width space, as `\u{200b}`, which JSON5 refuses.)
fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if u32::from(c) < 0x20 => out.push_str(&format!("\\u{:04x}", u32::from(c))),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// `transport/link/tls` of this identity: the lab CA, this machine's key
/// and certificate on the `side` (`listen` or `connect`), mutual TLS,
/// links closed when a certificate expires, and `extra` keys.
fn tls_json(identity: &Identity, side: &str, extra: &str) -> String {
    format!(
        "{{root_ca_certificate:{},{side}_private_key:{},{side}_certificate:{},enable_mtls:true,close_link_on_expiration:true{extra}}}",
        json_string(&identity.file(CA_FILE)),
        json_string(&identity.file(KEY_FILE)),
        json_string(&identity.file(CERT_FILE))
    )
}

/// Zenoh `access_control` rules for `access` (JSON5): default deny; every
/// active member may subscribe, query and receive under `openarm/**`; each
/// role may put on [`Role::put_keys`].
pub fn access_control_json(access: &AccessList) -> String {
    const EVERY_MESSAGE: &str = "[\"put\",\"delete\",\"declare_subscriber\",\"query\",\"declare_queryable\",\"reply\",\"liveliness_token\",\"declare_liveliness_subscriber\",\"liveliness_query\"]";
    const READ_MESSAGES: &str = "[\"declare_subscriber\",\"query\",\"liveliness_token\",\"declare_liveliness_subscriber\",\"liveliness_query\"]";
    let members: Vec<&str> = access.active().map(|m| m.name.as_str()).collect();
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    if !members.is_empty() {
        rules.push(format!(
            "{{id:\"receive\",messages:{EVERY_MESSAGE},flows:[\"egress\"],permission:\"allow\",key_exprs:[\"openarm/**\"]}}"
        ));
        rules.push(format!(
            "{{id:\"read\",messages:{READ_MESSAGES},flows:[\"ingress\"],permission:\"allow\",key_exprs:[\"openarm/**\"]}}"
        ));
        subjects.push(format!("{{id:\"members\",cert_common_names:{}}}", json_list(&members)));
        policies.push("{rules:[\"receive\",\"read\"],subjects:[\"members\"]}".to_owned());
    }
    for role in Role::CLIENTS {
        let names: Vec<&str> = access
            .active()
            .filter(|m| m.role == role)
            .map(|m| m.name.as_str())
            .collect();
        if names.is_empty() || role.put_keys().is_empty() {
            continue;
        }
        rules.push(format!(
            "{{id:\"put_{role}\",messages:[\"put\"],flows:[\"ingress\"],permission:\"allow\",key_exprs:{}}}",
            json_list(role.put_keys())
        ));
        subjects.push(format!("{{id:\"{role}\",cert_common_names:{}}}", json_list(&names)));
        policies.push(format!("{{rules:[\"put_{role}\"],subjects:[\"{role}\"]}}"));
    }
    format!(
        "{{enabled:true,default_permission:\"deny\",rules:[{}],subjects:[{}],policies:[{}]}}",
        rules.join(","),
        subjects.join(","),
        policies.join(",")
    )
}

/// The robot node in the secure profile: a router listening on `listen`
/// (QUIC only; the default `tcp/127.0.0.1:7447` becomes
/// [`DEFAULT_SECURE_ENDPOINT`]), mutual TLS, access control from the
/// identity's `access.toml`.
pub fn secure_router_config(identity: &Identity, listen: &[&str]) -> Result<zenoh::Config, TransportError> {
    if identity.role != Role::Node {
        return Err(SecureError::WrongRole {
            dir: identity.dir.clone(),
            name: identity.name.clone(),
            role: identity.role,
            wanted: "the node's identity (LAB/node)".into(),
        }
        .into());
    }
    let access = identity.access()?;
    let listen = quic_endpoints(listen)?;
    let listen: Vec<&str> = listen.iter().map(String::as_str).collect();
    let mut config = crate::router_config(&listen, &[])?;
    insert(&mut config, "transport/link/tls", &tls_json(identity, "listen", ""))?;
    insert(&mut config, "access_control", &access_control_json(&access))?;
    Ok(config)
}

/// A client of the node in the secure profile: connects over QUIC to
/// `connect` (the default `tcp/127.0.0.1:7447` becomes
/// [`DEFAULT_SECURE_ENDPOINT`]) with this machine's certificate, and
/// checks the node's certificate against the lab CA and the dialled host
/// name.
pub fn secure_client_config(
    identity: &Identity,
    connect: &[&str],
    wait: Option<Duration>,
) -> Result<zenoh::Config, TransportError> {
    let connect = quic_endpoints(connect)?;
    let connect: Vec<&str> = connect.iter().map(String::as_str).collect();
    let mut config = crate::client_config(&connect, wait)?;
    insert(
        &mut config,
        "transport/link/tls",
        &tls_json(identity, "connect", ",verify_name_on_connect:true"),
    )?;
    Ok(config)
}

/// What every client binary calls: the plain client of `node` without
/// `secure`, else the secure client with the identity in `secure` (its
/// certificate must be valid now).
pub fn connect_config(
    node: &str,
    secure: Option<&Path>,
    wait: Option<Duration>,
) -> Result<zenoh::Config, TransportError> {
    match secure {
        None => crate::client_config(&[node], wait),
        Some(dir) => {
            let identity = Identity::load(dir)?;
            identity.check_valid_now()?;
            secure_client_config(&identity, &[node], wait)
        }
    }
}

/// A lab directory: the CA, the roster, the identities it issued.
#[derive(Debug)]
pub struct Lab {
    dir: PathBuf,
    ca_pem: String,
    ca_key: rcgen::KeyPair,
    roster: AccessList,
}

fn valid_name(name: &str) -> Result<(), SecureError> {
    if !name.is_empty() && name.len() <= 64 && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        Ok(())
    } else {
        Err(SecureError::BadName(name.to_owned()))
    }
}

fn dates(validity: Validity) -> (time::OffsetDateTime, time::OffsetDateTime) {
    (
        Validity::date(validity.not_before_unix_secs),
        Validity::date(validity.not_after_unix_secs),
    )
}

impl Lab {
    /// A new lab in `dir` (which must not hold one): the CA (valid 10
    /// years) and the node's identity, valid for `node_hosts` (host names
    /// or IP addresses clients dial; `localhost` and `127.0.0.1` are always
    /// added) for `node_validity`.
    pub fn init(
        dir: &Path,
        lab_name: &str,
        node_hosts: &[String],
        node_validity: Validity,
    ) -> Result<Self, SecureError> {
        let ca_dir = dir.join("ca");
        if ca_dir.join(CA_FILE).exists() {
            return Err(SecureError::LabExists(dir.to_owned()));
        }
        std::fs::create_dir_all(&ca_dir).map_err(io(&ca_dir))?;
        let mut params = rcgen::CertificateParams::default();
        params.distinguished_name = rcgen::DistinguishedName::new();
        params
            .distinguished_name
            .push(rcgen::DnType::CommonName, format!("{lab_name} OpenArm lab CA"));
        params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Constrained(0));
        params.key_usages = vec![
            rcgen::KeyUsagePurpose::KeyCertSign,
            rcgen::KeyUsagePurpose::CrlSign,
            rcgen::KeyUsagePurpose::DigitalSignature,
        ];
        (params.not_before, params.not_after) = dates(Validity::days_from_now(3650));
        let ca_key = rcgen::KeyPair::generate()?;
        let ca = params.self_signed(&ca_key)?;
        write(&ca_dir.join(CA_FILE), &ca.pem(), false)?;
        write(&ca_dir.join("ca.key.pem"), &ca_key.serialize_pem(), true)?;
        let mut hosts: Vec<String> = vec!["localhost".into(), "127.0.0.1".into()];
        for h in node_hosts {
            if !hosts.contains(h) {
                hosts.push(h.clone());
            }
        }
        let mut lab = Self {
            dir: dir.to_owned(),
            ca_pem: ca.pem(),
            ca_key,
            roster: AccessList {
                node_hosts: hosts,
                member: Vec::new(),
            },
        };
        lab.write_identity(NODE_NAME, Role::Node, node_validity)?;
        lab.save()?;
        Ok(lab)
    }

    /// An existing lab.
    pub fn open(dir: &Path) -> Result<Self, SecureError> {
        let fix = format!(
            "{} should be a lab directory made by `openarm-node secure init`",
            dir.display()
        );
        let ca_pem = read(&dir.join("ca").join(CA_FILE), &fix)?;
        let key_path = dir.join("ca").join("ca.key.pem");
        let ca_key = rcgen::KeyPair::from_pem(&read(&key_path, &fix)?).map_err(|e| SecureError::Parse {
            path: key_path,
            reason: e.to_string(),
        })?;
        let roster = read_toml(&dir.join(ROSTER_FILE), &fix)?;
        Ok(Self {
            dir: dir.to_owned(),
            ca_pem,
            ca_key,
            roster,
        })
    }

    /// The roster.
    pub fn roster(&self) -> &AccessList {
        &self.roster
    }

    /// The directory of a member's identity.
    pub fn identity_dir(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn write_identity(&mut self, name: &str, role: Role, validity: Validity) -> Result<PathBuf, SecureError> {
        let mut params = if role == Role::Node {
            rcgen::CertificateParams::new(self.roster.node_hosts.clone())?
        } else {
            rcgen::CertificateParams::new(vec![name.to_owned()])?
        };
        params.distinguished_name = rcgen::DistinguishedName::new();
        params.distinguished_name.push(rcgen::DnType::CommonName, name);
        params.key_usages = vec![
            rcgen::KeyUsagePurpose::DigitalSignature,
            rcgen::KeyUsagePurpose::KeyEncipherment,
        ];
        params.extended_key_usages = if role == Role::Node {
            vec![
                rcgen::ExtendedKeyUsagePurpose::ServerAuth,
                rcgen::ExtendedKeyUsagePurpose::ClientAuth,
            ]
        } else {
            vec![rcgen::ExtendedKeyUsagePurpose::ClientAuth]
        };
        (params.not_before, params.not_after) = dates(validity);
        params.use_authority_key_identifier_extension = true;
        let key = rcgen::KeyPair::generate()?;
        let issuer = rcgen::Issuer::from_ca_cert_pem(&self.ca_pem, &self.ca_key)?;
        let cert = params.signed_by(&key, &issuer)?;
        let out = self.identity_dir(name);
        std::fs::create_dir_all(&out).map_err(io(&out))?;
        write(&out.join(CA_FILE), &self.ca_pem, false)?;
        write(&out.join(CERT_FILE), &cert.pem(), false)?;
        write(&out.join(KEY_FILE), &key.serialize_pem(), true)?;
        write_toml(
            &out.join(IDENTITY_FILE),
            &IdentityFile {
                name: name.to_owned(),
                role,
            },
        )?;
        if role != Role::Node {
            self.roster.member.push(Member {
                name: name.to_owned(),
                role,
                not_after: validity.not_after(),
                revoked: false,
            });
        }
        Ok(out)
    }

    fn save(&self) -> Result<(), SecureError> {
        write_toml(&self.dir.join(ROSTER_FILE), &self.roster)?;
        let active = AccessList {
            node_hosts: self.roster.node_hosts.clone(),
            member: self.roster.active().cloned().collect(),
        };
        write_toml(&self.identity_dir(NODE_NAME).join(ACCESS_FILE), &active)
    }

    /// Issue a certificate for a new member: writes `LAB/<name>/` and adds
    /// it to the roster and the node's access list.
    pub fn issue(&mut self, name: &str, role: Role, validity: Validity) -> Result<PathBuf, SecureError> {
        valid_name(name)?;
        if role == Role::Node || name == NODE_NAME || name == "ca" {
            return Err(SecureError::BadName(name.to_owned()));
        }
        if self.roster.active().any(|m| m.name == name) {
            return Err(SecureError::Duplicate(name.to_owned()));
        }
        // A revoked name issued again: the old entry stays, marked.
        let out = self.write_identity(name, role, validity)?;
        self.save()?;
        Ok(out)
    }

    /// Revoke a member: marked on the roster, removed from the node's
    /// access list (copy `LAB/node/access.toml` to the robot PC and restart
    /// the node), its identity directory deleted here.
    pub fn revoke(&mut self, name: &str) -> Result<(), SecureError> {
        let member = self
            .roster
            .member
            .iter_mut()
            .find(|m| m.name == name && !m.revoked)
            .ok_or_else(|| SecureError::NoSuchMember(name.to_owned()))?;
        member.revoked = true;
        self.save()?;
        let dir = self.identity_dir(name);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab() -> (tempfile::TempDir, Lab) {
        let dir = tempfile::tempdir().unwrap();
        let lab = Lab::init(dir.path(), "test", &["10.0.0.1".into()], Validity::days_from_now(30)).unwrap();
        (dir, lab)
    }

    #[test]
    fn a_lab_issues_identities_that_load_and_its_roster_drives_the_access_rules() {
        let (_dir, mut lab) = lab();
        let console = lab
            .issue("console", Role::Operator, Validity::days_from_now(30))
            .unwrap();
        lab.issue("viewer-1", Role::Viewer, Validity::days_from_now(30))
            .unwrap();
        let id = Identity::load(&console).unwrap();
        assert_eq!((id.name.as_str(), id.role), ("console", Role::Operator));
        id.check_valid_now().unwrap();
        let node = Identity::load(&lab.identity_dir(NODE_NAME)).unwrap();
        assert_eq!(node.role, Role::Node);
        let access = node.access().unwrap();
        assert_eq!(access.active().count(), 2);
        assert!(access.node_hosts.contains(&"10.0.0.1".to_owned()));
        let acl = access_control_json(&access);
        assert!(acl.contains("default_permission:\"deny\""));
        assert!(
            acl.contains("{id:\"operator\",cert_common_names:[\"console\"]}"),
            "{acl}"
        );
        assert!(!acl.contains("{id:\"viewer\""), "viewers put nothing: {acl}");
        // Zenoh accepts the rules.
        secure_router_config(&node, &[DEFAULT_NODE_ENDPOINT]).unwrap();

        lab.revoke("console").unwrap();
        let access = node.access().unwrap();
        assert_eq!(
            access.active().map(|m| m.name.as_str()).collect::<Vec<_>>(),
            ["viewer-1"]
        );
        assert!(!access_control_json(&access).contains("\"console\""));
        assert!(!console.exists());
        assert!(matches!(lab.revoke("console"), Err(SecureError::NoSuchMember(_))));
        // A lab reopened sees the same roster.
        let reopened = Lab::open(lab.dir.as_path()).unwrap();
        assert_eq!(reopened.roster(), lab.roster());
    }

    #[test]
    fn paths_go_into_the_zenoh_config_as_json_strings() {
        assert_eq!(json_string("/lab/é \"x\"\\y"), "\"/lab/é \\\"x\\\"\\\\y\"");
        let dir = tempfile::tempdir().unwrap();
        let lab_dir = dir.path().join("labé \"q\"\u{200b}");
        let lab = Lab::init(&lab_dir, "t", &[], Validity::days_from_now(1)).unwrap();
        let node = Identity::load(&lab.identity_dir(NODE_NAME)).unwrap();
        // Zenoh parses it (written with `{:?}`, the zero-width space broke it).
        secure_router_config(&node, &[DEFAULT_NODE_ENDPOINT]).unwrap();
    }

    #[test]
    fn bad_names_endpoints_roles_and_dates_are_named() {
        let (dir, mut lab) = lab();
        assert!(matches!(
            lab.issue("a/b", Role::Viewer, Validity::days_from_now(1)),
            Err(SecureError::BadName(_))
        ));
        assert!(matches!(
            lab.issue("node", Role::Viewer, Validity::days_from_now(1)),
            Err(SecureError::BadName(_))
        ));
        lab.issue("p", Role::Policy, Validity::days_from_now(1)).unwrap();
        assert!(matches!(
            lab.issue("p", Role::Viewer, Validity::days_from_now(1)),
            Err(SecureError::Duplicate(_))
        ));
        assert!(matches!("pilot".parse::<Role>(), Err(SecureError::UnknownRole(_))));
        assert!(matches!(
            Lab::init(dir.path(), "x", &[], Validity::days_from_now(1)),
            Err(SecureError::LabExists(_))
        ));
        let policy = Identity::load(&lab.identity_dir("p")).unwrap();
        let err = secure_client_config(&policy, &["tcp/10.0.0.1:7447"], None).unwrap_err();
        assert!(err.to_string().contains("not a QUIC endpoint"), "{err}");
        let err = secure_client_config(&policy, &["tls/10.0.0.1:7447"], None).unwrap_err();
        assert!(err.to_string().contains("zenoh#2557"), "{err}");
        let err = secure_router_config(&policy, &["quic/0.0.0.0:7447"]).unwrap_err();
        assert!(err.to_string().contains("role policy"), "{err}");
        let now = unix_now_secs();
        let old = Validity {
            not_before_unix_secs: now - 3 * 86_400,
            not_after_unix_secs: now - 86_400,
        };
        let expired = Identity::load(&lab.issue("old", Role::Viewer, old).unwrap()).unwrap();
        assert_eq!(expired.validity, old);
        let err = expired.check_valid_now().unwrap_err();
        assert!(err.to_string().contains("is not valid now"), "{err}");
        let missing = tempfile::tempdir().unwrap();
        let err = Identity::load(missing.path()).unwrap_err();
        assert!(matches!(err, SecureError::Missing { .. }), "{err}");
    }
}
