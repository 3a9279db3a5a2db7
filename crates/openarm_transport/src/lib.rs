//! # openarm_transport
//!
//! Typed Zenoh publish/subscribe over [`openarm_msgs`], and the Zenoh
//! configurations of the stack. Call sites never touch bytes: publishers
//! take messages, subscribers hand out decoded messages (or the decode
//! error, with the key it came on).
//!
//! ## Configurations
//! * [`local_node_config`]: the robot node's default. Router mode (the
//!   node forwards between the processes connected to it: Zenoh peers do
//!   not forward for others), listens on `tcp/127.0.0.1:7447` only,
//!   multicast scouting off: works with zero setup on one machine and
//!   nothing leaves the host.
//! * [`local_client_config`]: every other process's default: a Zenoh
//!   client of the node at `tcp/127.0.0.1:7447` (the node routes between
//!   its clients), listens nowhere, no scouting. [`client_config`] is the
//!   same with other endpoints.
//! * [`endpoints_config`]: explicit listen/connect endpoints (tests use
//!   `unixsock-stream/<path>`: no ports to race for).
//! * [`config_from_file`]: a Zenoh JSON5 config for multi-machine use
//!   (example: `config/zenoh-multi-machine.json5`).
//!
//! * [`secure`]: the secure lab profile (mutual TLS, access control by
//!   certificate name, default deny) and the lab CA that issues its
//!   certificates.
//!
//! Compiled transports: TCP, TLS and Unix stream sockets (the crate
//! features of `zenoh` are trimmed to these).

use std::marker::PhantomData;
use std::path::Path;
use std::sync::Arc;

use openarm_msgs::{DecodeError, Message, encode};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

pub use openarm_msgs;
pub use zenoh;

pub mod secure;

/// Default endpoint of the robot node.
pub const DEFAULT_NODE_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// What went wrong with Zenoh.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// A configuration value was refused.
    #[error("invalid Zenoh configuration `{key}` = {value}: {source}")]
    Config {
        /// The key.
        key: String,
        /// The value.
        value: String,
        /// What Zenoh said.
        #[source]
        source: zenoh::Error,
    },
    /// The configuration file could not be read or parsed.
    #[error("cannot load Zenoh configuration {path}: {source}")]
    ConfigFile {
        /// The file.
        path: String,
        /// What Zenoh said.
        #[source]
        source: zenoh::Error,
    },
    /// The session could not be opened (endpoint in use, bad endpoint, …).
    #[error(
        "cannot open the Zenoh session: {source} (is a listen endpoint already in use by another process, or a connect endpoint wrong?)"
    )]
    Open {
        /// What Zenoh said.
        #[source]
        source: zenoh::Error,
    },
    /// Declaring a publisher, subscriber or queryable failed.
    #[error("cannot declare {what} on `{key}`: {source}")]
    Declare {
        /// Publisher, subscriber, queryable.
        what: &'static str,
        /// The key expression.
        key: String,
        /// What Zenoh said.
        #[source]
        source: zenoh::Error,
    },
    /// A query failed or got no valid answer.
    #[error("query on `{key}` failed: {reason}")]
    Query {
        /// The key expression.
        key: String,
        /// What went wrong.
        reason: String,
    },
    /// The secure profile's files or endpoints.
    #[error(transparent)]
    Secure(#[from] secure::SecureError),
    /// A put failed.
    #[error("cannot publish on `{key}`: {source}")]
    Put {
        /// The key expression.
        key: String,
        /// What Zenoh said.
        #[source]
        source: zenoh::Error,
    },
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), TransportError> {
    config
        .insert_json5(key, value)
        .map_err(|source| TransportError::Config {
            key: key.to_owned(),
            value: value.to_owned(),
            source,
        })
}

fn json_list(items: &[&str]) -> String {
    let quoted: Vec<String> = items.iter().map(|e| format!("\"{e}\"")).collect();
    format!("[{}]", quoted.join(","))
}

/// Peer mode with explicit endpoints, no multicast scouting (nothing
/// leaves the host unless an endpoint says so).
pub fn endpoints_config(listen: &[&str], connect: &[&str]) -> Result<zenoh::Config, TransportError> {
    let mut config = zenoh::Config::default();
    insert(&mut config, "mode", "\"peer\"")?;
    insert(&mut config, "scouting/multicast/enabled", "false")?;
    insert(&mut config, "listen/endpoints", &json_list(listen))?;
    insert(&mut config, "connect/endpoints", &json_list(connect))?;
    Ok(config)
}

/// Router mode with explicit endpoints, no multicast scouting: what the
/// robot node runs, so that every process connects to the node alone and
/// the node forwards between them (Zenoh peers do not forward for others).
pub fn router_config(listen: &[&str], connect: &[&str]) -> Result<zenoh::Config, TransportError> {
    let mut config = endpoints_config(listen, connect)?;
    insert(&mut config, "mode", "\"router\"")?;
    Ok(config)
}

/// Client mode connected to `connect` (the robot node): everything goes
/// through the node, which routes; the session listens nowhere. Opening
/// waits for the node: for ever with `wait` = `None` (a recorder or a
/// console may start before the node), else at most `wait`.
pub fn client_config(connect: &[&str], wait: Option<std::time::Duration>) -> Result<zenoh::Config, TransportError> {
    let mut config = zenoh::Config::default();
    insert(&mut config, "mode", "\"client\"")?;
    insert(&mut config, "scouting/multicast/enabled", "false")?;
    insert(&mut config, "connect/endpoints", &json_list(connect))?;
    let timeout_ms = wait.map_or(-1, |w| i64::try_from(w.as_millis()).unwrap_or(i64::MAX).max(1));
    insert(&mut config, "connect/timeout_ms", &timeout_ms.to_string())?;
    insert(
        &mut config,
        "connect/retry",
        "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }",
    )?;
    Ok(config)
}

/// A Unix-socket endpoint of this process's own, `name` telling it apart
/// (`unixsock-stream/<temp dir>/openarm-<name>-<pid>.sock`; a stale socket
/// file of that name is removed): processes on one machine, nothing on the
/// network, no port to collide with. What the tests and benches listen on.
pub fn local_socket_endpoint(name: &str) -> String {
    let path = std::env::temp_dir().join(format!("openarm-{name}-{}.sock", std::process::id()));
    std::fs::remove_file(&path).ok();
    format!("unixsock-stream/{}", path.display())
}

/// The robot node's default: a router listening on `tcp/127.0.0.1:7447` only.
pub fn local_node_config() -> Result<zenoh::Config, TransportError> {
    router_config(&[DEFAULT_NODE_ENDPOINT], &[])
}

/// Everyone else's default: a client of the local node.
pub fn local_client_config() -> Result<zenoh::Config, TransportError> {
    client_config(&[DEFAULT_NODE_ENDPOINT], None)
}

/// A Zenoh JSON5 configuration file.
pub fn config_from_file(path: &Path) -> Result<zenoh::Config, TransportError> {
    zenoh::Config::from_file(path).map_err(|source| TransportError::ConfigFile {
        path: path.display().to_string(),
        source,
    })
}

/// An open Zenoh session.
#[derive(Clone)]
pub struct Session {
    inner: zenoh::Session,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("zid", &self.inner.zid().to_string())
            .finish()
    }
}

impl Session {
    /// Open a session.
    pub fn open(config: zenoh::Config) -> Result<Self, TransportError> {
        let inner = zenoh::open(config)
            .wait()
            .map_err(|source| TransportError::Open { source })?;
        Ok(Self { inner })
    }

    /// The underlying Zenoh session.
    pub fn zenoh(&self) -> &zenoh::Session {
        &self.inner
    }

    fn declare_publisher(
        &self,
        key: &str,
        type_name: &str,
        reliable: bool,
    ) -> Result<zenoh::pubsub::Publisher<'static>, TransportError> {
        self.inner
            .declare_publisher(key.to_owned())
            .encoding(Encoding::APPLICATION_CDR.with_schema(type_name.to_owned()))
            .congestion_control(if reliable {
                CongestionControl::Block
            } else {
                CongestionControl::Drop
            })
            .wait()
            .map_err(|source| TransportError::Declare {
                what: "publisher",
                key: key.to_owned(),
                source,
            })
    }

    /// A publisher of `M` on `key`. `reliable` streams block instead of
    /// dropping under congestion (modes, commands); sensor streams drop.
    pub fn publisher<M: Message>(&self, key: &str, reliable: bool) -> Result<Publisher<M>, TransportError> {
        Ok(Publisher {
            inner: self.declare_publisher(key, M::TYPE_NAME, reliable)?,
            key: key.to_owned(),
            _message: PhantomData,
        })
    }

    /// A publisher of payloads already encoded as `type_name` (a replay of
    /// recorded bytes).
    pub fn raw_publisher(&self, key: &str, type_name: &str, reliable: bool) -> Result<RawPublisher, TransportError> {
        Ok(RawPublisher {
            inner: self.declare_publisher(key, type_name, reliable)?,
            key: key.to_owned(),
        })
    }

    /// Subscribe to `M` on `key` (wildcards allowed); `callback` runs on a
    /// Zenoh thread with the key the sample came on and the decoded message.
    pub fn subscribe<M, F>(&self, key: &str, callback: F) -> Result<Subscription, TransportError>
    where
        M: Message + Send + 'static,
        F: Fn(&str, Result<M, DecodeError>) + Send + Sync + 'static,
    {
        self.subscribe_raw(key, move |key, bytes| callback(key, openarm_msgs::decode::<M>(bytes)))
    }

    /// Subscribe to raw payloads on `key` (wildcards allowed): `callback`
    /// gets the key the sample came on and its bytes, untouched (what a
    /// recorder writes).
    pub fn subscribe_raw<F>(&self, key: &str, callback: F) -> Result<Subscription, TransportError>
    where
        F: Fn(&str, &[u8]) + Send + Sync + 'static,
    {
        let inner = self
            .inner
            .declare_subscriber(key.to_owned())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                callback(sample.key_expr().as_str(), &bytes);
            })
            .wait()
            .map_err(|source| TransportError::Declare {
                what: "subscriber",
                key: key.to_owned(),
                source,
            })?;
        Ok(Subscription { _inner: inner })
    }

    /// Answer queries on `key` with the message `answer` builds at query time.
    pub fn serve<M, F>(&self, key: &str, answer: F) -> Result<Queryable, TransportError>
    where
        M: Message,
        F: Fn() -> M + Send + Sync + 'static,
    {
        self.serve_fallible(key, move || Ok(answer()))
    }

    /// Answer queries on `key` with the message `answer` builds at query
    /// time, or with an error reply carrying its reason (the asker's
    /// [`Session::get`] names it).
    pub fn serve_fallible<M, F>(&self, key: &str, answer: F) -> Result<Queryable, TransportError>
    where
        M: Message,
        F: Fn() -> Result<M, String> + Send + Sync + 'static,
    {
        let reply_key = key.to_owned();
        let inner = self
            .inner
            .declare_queryable(key.to_owned())
            .callback(move |query| match answer() {
                Ok(m) => {
                    query
                        .reply(reply_key.clone(), encode(&m))
                        .encoding(Encoding::APPLICATION_CDR.with_schema(M::TYPE_NAME))
                        .wait()
                        .ok();
                }
                Err(reason) => {
                    query.reply_err(reason).wait().ok();
                }
            })
            .wait()
            .map_err(|source| TransportError::Declare {
                what: "queryable",
                key: key.to_owned(),
                source,
            })?;
        Ok(Queryable { _inner: inner })
    }

    /// Ask `key` and decode the first answer as `M`, waiting at most
    /// `timeout`; also returns the answer's bytes as they came (a recorder
    /// stores those).
    pub fn get_with_bytes<M: Message>(
        &self,
        key: &str,
        timeout: std::time::Duration,
    ) -> Result<(M, Vec<u8>), TransportError> {
        let err = |reason: String| TransportError::Query {
            key: key.to_owned(),
            reason,
        };
        let replies = self
            .inner
            .get(key)
            .timeout(timeout)
            .wait()
            .map_err(|e| err(e.to_string()))?;
        let mut last_error = None;
        while let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => {
                    let bytes = sample.payload().to_bytes().into_owned();
                    match openarm_msgs::decode::<M>(&bytes) {
                        Ok(m) => return Ok((m, bytes)),
                        Err(e) => last_error = Some(format!("the answer is not a valid {}: {e}", M::TYPE_NAME)),
                    }
                }
                Err(e) => {
                    let reason = e
                        .payload()
                        .try_to_string()
                        .map_or_else(|_| format!("{e:?}"), |s| s.into_owned());
                    last_error = Some(format!("error reply: {reason}"));
                }
            }
        }
        Err(err(last_error.unwrap_or_else(|| {
            format!("no answer within {timeout:?}: is the process serving it running and connected?")
        })))
    }

    /// Ask `key` and decode the first answer as `M`, waiting at most
    /// `timeout`. No answer (nobody serves the key) is an error that says so.
    pub fn get<M: Message>(&self, key: &str, timeout: std::time::Duration) -> Result<M, TransportError> {
        self.get_with_bytes(key, timeout).map(|(m, _)| m)
    }

    /// Answer queries on `<prefix>/<type name>` with that type's ros2msg
    /// schema, for tools that decode without this repository.
    pub fn serve_schemas(
        &self,
        prefix: &str,
        schemas: &[(&'static str, &'static str)],
    ) -> Result<Queryable, TransportError> {
        let table: Arc<Vec<(String, &'static str)>> = Arc::new(
            schemas
                .iter()
                .map(|(name, schema)| (format!("{prefix}/{name}"), *schema))
                .collect(),
        );
        let key = format!("{prefix}/**");
        let inner = self
            .inner
            .declare_queryable(key.clone())
            .callback(move |query| {
                for (name, schema) in table.iter() {
                    let matches = zenoh::key_expr::KeyExpr::try_from(name.as_str())
                        .map(|k| query.key_expr().intersects(&k))
                        .unwrap_or(false);
                    if matches {
                        query.reply(name.clone(), *schema).wait().ok();
                    }
                }
            })
            .wait()
            .map_err(|source| TransportError::Declare {
                what: "queryable",
                key,
                source,
            })?;
        Ok(Queryable { _inner: inner })
    }
}

/// A typed publisher.
pub struct Publisher<M> {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
    _message: PhantomData<fn(&M)>,
}

impl<M> std::fmt::Debug for Publisher<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher").field("key", &self.key).finish()
    }
}

impl<M: Message> Publisher<M> {
    /// Encode and publish.
    pub fn put(&self, message: &M) -> Result<(), TransportError> {
        self.put_encoded(encode(message))
    }

    /// Publish bytes already encoded with [`openarm_msgs::encode`] (the same
    /// bytes a recorder writes to MCAP).
    pub fn put_encoded(&self, bytes: Vec<u8>) -> Result<(), TransportError> {
        self.inner.put(bytes).wait().map_err(|source| TransportError::Put {
            key: self.key.clone(),
            source,
        })
    }

    /// The key expression.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Wait until at least one subscriber matches this publisher, at most
    /// `timeout`; true when one does. Lets a publisher start only once its
    /// recorder is listening (Zenoh drops samples nobody subscribes to).
    pub fn wait_matched(&self, timeout: std::time::Duration) -> bool {
        if self.inner.matching_status().wait().is_ok_and(|s| s.matching()) {
            return true;
        }
        let Ok(listener) = self.inner.matching_listener().wait() else {
            return false;
        };
        let deadline = std::time::Instant::now() + timeout;
        // The status may have changed between the check and the listener.
        if self.inner.matching_status().wait().is_ok_and(|s| s.matching()) {
            return true;
        }
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match listener.recv_timeout(left) {
                Ok(Some(status)) if status.matching() => return true,
                Ok(Some(_)) => {}
                Ok(None) | Err(_) => return false,
            }
        }
    }
}

/// A publisher of raw (already encoded) payloads.
pub struct RawPublisher {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
}

impl std::fmt::Debug for RawPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawPublisher").field("key", &self.key).finish()
    }
}

impl RawPublisher {
    /// Publish `bytes` as they are.
    pub fn put(&self, bytes: &[u8]) -> Result<(), TransportError> {
        self.inner
            .put(bytes.to_vec())
            .wait()
            .map_err(|source| TransportError::Put {
                key: self.key.clone(),
                source,
            })
    }
}

/// Keeps a subscription alive; dropping it unsubscribes.
pub struct Subscription {
    _inner: zenoh::pubsub::Subscriber<()>,
}

impl std::fmt::Debug for Subscription {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Subscription")
    }
}

/// Keeps a queryable alive; dropping it undeclares it.
pub struct Queryable {
    _inner: zenoh::query::Queryable<()>,
}

impl std::fmt::Debug for Queryable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Queryable")
    }
}
