//! The iceoryx2 node of one process and the typed ports built from `ipc-schema`.
//!
//! Every channel is created or opened here and only here, from the channel's compile-time QoS,
//! so no two processes can disagree about a channel's QoS. Each publish-subscribe channel is
//! paired with an event service of the same name: a subscriber cannot be attached to a WaitSet,
//! its listener can, and the publisher notifies after every send.

use crate::clock::monotonic_ns;
use crate::config::{ConfigFile, DeploymentConfig, WaitMode};
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2_bb_elementary_traits::type_name::TypeName;
use ipc_schema::channels::{Channel, Events, service_name};
use ipc_schema::{Event, EventBatchHeader, Stamped};
use std::mem::MaybeUninit;

/// The service type of every evcatch port: inter-process, single-threaded ports.
pub type Svc = ipc::Service;

type PubSubBuilder<C> = iceoryx2::service::builder::publish_subscribe::Builder<
    <C as Channel>::Payload,
    <C as Channel>::Header,
    Svc,
>;
type PubSubFactory<C> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    Svc,
    <C as Channel>::Payload,
    <C as Channel>::Header,
>;

/// An IPC failure, naming the channel.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The iceoryx2 settings are unusable (prefix, root, config file).
    #[error("iceoryx2 setup: {0}")]
    Setup(String),
    /// The channel exists with another payload type, version or layout.
    #[error(
        "channel `{channel}` exists with a different payload type or layout than `{ours}` \
         (a peer built against another schema version?)"
    )]
    WrongType {
        /// Full service name.
        channel: String,
        /// Our payload's type name.
        ours: String,
    },
    /// Any other failure to open, create or use a channel.
    #[error("channel `{channel}`: {what}")]
    Channel {
        /// Full service name.
        channel: String,
        /// What failed.
        what: String,
    },
}

/// The process's iceoryx2 node, bound to one deployment instance.
pub struct Ipc {
    // Declared first so it is dropped before the domain is released (see `Drop`).
    node: std::mem::ManuallyDrop<Node<Svc>>,
    instance: String,
    config: iceoryx2::config::Config,
}

impl std::fmt::Debug for Ipc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ipc")
            .field("instance", &self.instance)
            .finish_non_exhaustive()
    }
}

impl Drop for Ipc {
    /// Drops the node, then, if it was the last live node of the domain, removes iceoryx2's
    /// per-domain counter segment, so a process that exits last leaves /dev/shm as it found it.
    fn drop(&mut self) {
        // SAFETY: `node` is never used after this.
        unsafe { std::mem::ManuallyDrop::drop(&mut self.node) };
        let _ = Self::cleanup_domain(&self.config, None);
    }
}

/// Builds the iceoryx2 config of a deployment: the configured iceoryx2 file (or defaults),
/// then the prefix and root overrides.
pub fn iceoryx2_config(
    file: &ConfigFile,
    dep: &DeploymentConfig,
) -> Result<iceoryx2::config::Config, IpcError> {
    let mut config = match &dep.iceoryx2_config {
        Some(p) => {
            let path = file.resolve(p);
            let text = path.to_string_lossy().to_string();
            // iceoryx2 (0.10) reads the file's bytes into a `String` unchecked: a file that is
            // not UTF-8 must be refused here, or its parser panics on it.
            let bytes = crate::input::read(&path, crate::input::MAX_CONFIG_BYTES).map_err(|e| {
                IpcError::Setup(format!("cannot read iceoryx2 config `{text}`: {e}"))
            })?;
            if let Err(e) = std::str::from_utf8(&bytes) {
                return Err(IpcError::Setup(format!(
                    "iceoryx2 config `{text}` is not UTF-8 text ({e})"
                )));
            }
            let fp = FilePath::new(text.as_bytes())
                .map_err(|e| IpcError::Setup(format!("iceoryx2_config `{text}`: {e:?}")))?;
            iceoryx2::config::Config::from_file(&fp).map_err(|e| {
                IpcError::Setup(format!("cannot load iceoryx2 config `{text}`: {e}"))
            })?
        }
        None => iceoryx2::config::Config::default(),
    };
    if let Some(prefix) = &dep.iceoryx2_prefix {
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| IpcError::Setup(format!("iceoryx2_prefix `{prefix}`: {e:?}")))?;
    }
    if let Some(root) = &dep.iceoryx2_root {
        let resolved = file.resolve(root);
        // iceoryx2 creates the root's missing folders itself; a file in the way would only
        // show as an `InternalError` when the first node is created.
        if let Some(blocker) = resolved
            .ancestors()
            .find(|a| a.exists())
            .filter(|a| !a.is_dir())
        {
            return Err(IpcError::Setup(format!(
                "iceoryx2_root `{}`: `{}` is not a folder",
                resolved.display(),
                blocker.display()
            )));
        }
        let mut text = resolved.to_string_lossy().to_string();
        if !text.ends_with('/') {
            text.push('/');
        }
        let path = Path::new(text.as_bytes())
            .map_err(|e| IpcError::Setup(format!("iceoryx2_root `{text}`: {e:?}")))?;
        config.global.set_root_path(&path);
    }
    Ok(config)
}

impl Ipc {
    /// Creates the node `node_name` for the deployment described by `file`/`dep`.
    pub fn new(
        file: &ConfigFile,
        dep: &DeploymentConfig,
        node_name: &str,
    ) -> Result<Self, IpcError> {
        let config = iceoryx2_config(file, dep)?;
        let name = NodeName::new(node_name)
            .map_err(|e| IpcError::Setup(format!("node name `{node_name}`: {e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| {
                IpcError::Setup(format!(
                    "cannot create node `{node_name}` under iceoryx2 root `{}`: {e:?}",
                    config.global.root_path()
                ))
            })?;
        Ok(Ipc {
            node: std::mem::ManuallyDrop::new(node),
            instance: dep.instance.clone(),
            config,
        })
    }

    /// The underlying node.
    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }

    /// The iceoryx2 config every port of this process uses.
    pub fn config(&self) -> &iceoryx2::config::Config {
        &self.config
    }

    /// The deployment instance.
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// Full service name of channel `C` in this deployment.
    pub fn name_of<C: Channel>(&self) -> String {
        service_name(&self.instance, C::NAME)
    }

    fn service_name<C: Channel>(&self) -> Result<(String, ServiceName), IpcError> {
        let full = self.name_of::<C>();
        let sn = ServiceName::new(&full).map_err(|e| IpcError::Channel {
            channel: full.clone(),
            what: format!("bad name: {e:?}"),
        })?;
        Ok((full, sn))
    }

    fn pubsub<C: Channel>(
        &self,
        open: impl FnOnce(
            PubSubBuilder<C>,
        ) -> Result<PubSubFactory<C>, PublishSubscribeOpenOrCreateError>,
    ) -> Result<(String, PubSubFactory<C>), IpcError> {
        let (full, sn) = self.service_name::<C>()?;
        let q = C::QOS;
        let builder = self
            .node
            .service_builder(&sn)
            .publish_subscribe::<C::Payload>()
            .user_header::<C::Header>()
            .history_size(q.history_size)
            .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(q.max_nodes)
            .enable_safe_overflow(q.enable_safe_overflow);
        let service = open(builder).map_err(|e| match e {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IncompatibleTypes,
            ) => IpcError::WrongType {
                channel: full.clone(),
                // SAFETY: reading a type name has no precondition (the trait is unsafe to implement).
                ours: unsafe { <C::Payload as TypeName>::type_name() }.to_string(),
            },
            other => IpcError::Channel {
                channel: full.clone(),
                what: format!("{other:?}"),
            },
        })?;
        Ok((full, service))
    }

    fn event<C: Channel>(
        &self,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, IpcError> {
        let (full, sn) = self.service_name::<C>()?;
        self.node
            .service_builder(&sn)
            .event()
            .max_nodes(C::QOS.max_nodes + 8)
            .max_notifiers(C::QOS.max_publishers + 8)
            .max_listeners(C::QOS.max_subscribers + 4)
            .open_or_create()
            .map_err(|e| IpcError::Channel {
                channel: full,
                what: format!("event service: {e:?}"),
            })
    }

    /// A publisher on single-struct channel `C` (creating the channel if this process is first).
    pub fn outbox<C: Channel>(&self) -> Result<Outbox<C>, IpcError>
    where
        C::Payload: ZeroCopySend + Sized,
    {
        let (full, service) = self.pubsub::<C>(|b| b.open_or_create())?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(C::QOS.publisher_max_loaned_samples)
            .create()
            .map_err(|e| IpcError::Channel {
                channel: full.clone(),
                what: format!("publisher: {e:?}"),
            })?;
        self.finish_outbox::<C>(full, service, publisher)
    }

    /// A publisher on the event-batch channel (slices that grow by powers of two).
    pub fn events_outbox(&self) -> Result<Outbox<Events>, IpcError> {
        let (full, service) = self.pubsub::<Events>(|b| b.open_or_create())?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(Events::QOS.publisher_max_loaned_samples)
            .initial_max_slice_len(Events::QOS.initial_max_slice_len)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| IpcError::Channel {
                channel: full.clone(),
                what: format!("publisher: {e:?}"),
            })?;
        self.finish_outbox::<Events>(full, service, publisher)
    }

    fn finish_outbox<C: Channel>(
        &self,
        full: String,
        service: PubSubFactory<C>,
        publisher: Publisher<Svc, C::Payload, C::Header>,
    ) -> Result<Outbox<C>, IpcError> {
        let notifier = self
            .event::<C>()?
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::Channel {
                channel: full.clone(),
                what: format!("notifier: {e:?}"),
            })?;
        Ok(Outbox {
            service,
            publisher,
            notifier,
            channel: full,
            published: 0,
        })
    }

    /// A subscriber on single-struct channel `C` with the listener that wakes a WaitSet.
    pub fn inbox<C: Channel>(&self) -> Result<Inbox<C>, IpcError>
    where
        C::Payload: ZeroCopySend + Sized,
    {
        self.inbox_for::<C>(WaitMode::Waitset)
    }

    /// A subscriber on channel `C` for a reader that waits in `mode`: a busy-polling reader gets
    /// no listener, so publishers send it no wake-up (a syscall per sample otherwise).
    pub fn inbox_for<C: Channel>(&self, mode: WaitMode) -> Result<Inbox<C>, IpcError>
    where
        C::Payload: ZeroCopySend + Sized,
    {
        let (full, service) = self.pubsub::<C>(|b| b.open_or_create())?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Channel {
                channel: full.clone(),
                what: format!("subscriber: {e:?}"),
            })?;
        self.finish_inbox::<C>(full, subscriber, mode)
    }

    /// A subscriber on the event-batch channel.
    pub fn events_inbox(&self) -> Result<Inbox<Events>, IpcError> {
        self.events_inbox_for(WaitMode::Waitset)
    }

    /// A subscriber on the event-batch channel for a reader that waits in `mode`.
    pub fn events_inbox_for(&self, mode: WaitMode) -> Result<Inbox<Events>, IpcError> {
        let (full, service) = self.pubsub::<Events>(|b| b.open_or_create())?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Channel {
                channel: full.clone(),
                what: format!("subscriber: {e:?}"),
            })?;
        self.finish_inbox::<Events>(full, subscriber, mode)
    }

    fn finish_inbox<C: Channel>(
        &self,
        full: String,
        subscriber: Subscriber<Svc, C::Payload, C::Header>,
        mode: WaitMode,
    ) -> Result<Inbox<C>, IpcError> {
        let listener = match mode {
            WaitMode::BusyPoll => None,
            WaitMode::Waitset => Some(self.event::<C>()?.listener_builder().create().map_err(
                |e| IpcError::Channel {
                    channel: full.clone(),
                    what: format!("listener: {e:?}"),
                },
            )?),
        };
        Ok(Inbox {
            subscriber,
            listener,
            channel: full,
            received: Default::default(),
        })
    }

    /// Cleans a whole iceoryx2 domain (prefix + root) once a deployment has stopped: the stale
    /// resources of dead nodes, then — only if no other live node uses the domain — iceoryx2's
    /// persistent per-domain node-counter segment, which otherwise stays in /dev/shm forever.
    /// `own` is the caller's node, which does not count as another user.
    pub fn cleanup_domain(
        config: &iceoryx2::config::Config,
        own: Option<&Node<Svc>>,
    ) -> DomainCleanup {
        let dead_nodes = Self::cleanup_dead_nodes(config);
        let own_id = own.map(|n| *n.id());
        let mut others_alive = 0;
        let _ = Node::<Svc>::list(config, |state| {
            match state {
                NodeState::Alive(v) if Some(*v.id()) == own_id => {}
                NodeState::Dead(_) => {}
                _ => others_alive += 1,
            }
            CallbackProgression::Continue
        });
        let mut segment_removed = false;
        if others_alive == 0 {
            // SAFETY: no other live node uses this domain (checked just above); the segment only
            // hands out node ids when a node is created, and is recreated by the next one.
            segment_removed =
                unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Svc>(config) }
                    .unwrap_or(false);
        }
        DomainCleanup {
            dead_nodes,
            others_alive,
            segment_removed,
        }
    }

    /// Makes every shared-memory file of this domain private to its owner (mode 0600).
    /// iceoryx2 creates its per-domain management segment world-readable and -writable
    /// (0666) whatever the umask; the supervisor closes that after it created the domain.
    /// Returns how many files it changed.
    pub fn restrict_shm_permissions(config: &iceoryx2::config::Config) -> usize {
        use std::os::unix::fs::PermissionsExt;
        let prefix = config.global.prefix.to_string();
        let Ok(dir) = std::fs::read_dir("/dev/shm") else {
            return 0;
        };
        let mut changed = 0;
        for entry in dir.flatten() {
            if !entry.file_name().to_string_lossy().starts_with(&prefix) {
                continue;
            }
            let Ok(meta) = entry.metadata() else { continue };
            let mode = meta.permissions().mode();
            if mode & 0o077 != 0
                && std::fs::set_permissions(
                    entry.path(),
                    std::fs::Permissions::from_mode(mode & 0o700),
                )
                .is_ok()
            {
                changed += 1;
            }
        }
        changed
    }

    /// Removes the stale resources of every dead node of this iceoryx2 config. Returns how many
    /// dead nodes were cleaned. Reap children with `waitpid` first: an unreaped child still holds
    /// its liveness lock and looks alive.
    pub fn cleanup_dead_nodes(config: &iceoryx2::config::Config) -> usize {
        let mut cleaned = 0;
        let _ = Node::<Svc>::list(config, |state| {
            if let NodeState::Dead(view) = state
                && view.try_remove_stale_resources().is_ok()
            {
                cleaned += 1;
            }
            CallbackProgression::Continue
        });
        cleaned
    }
}

/// What `Ipc::cleanup_domain` did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DomainCleanup {
    /// Dead nodes whose stale resources were removed.
    pub dead_nodes: usize,
    /// Live nodes of other processes still in the domain (the segment is kept if > 0).
    pub others_alive: usize,
    /// The per-domain management segment was removed.
    pub segment_removed: bool,
}

/// A publisher on one channel plus the notifier that wakes its readers.
pub struct Outbox<C: Channel> {
    service: PubSubFactory<C>,
    publisher: Publisher<Svc, C::Payload, C::Header>,
    notifier: Notifier<Svc>,
    channel: String,
    published: u64,
}

impl<C: Channel> std::fmt::Debug for Outbox<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Outbox")
            .field("channel", &self.channel)
            .field("published", &self.published)
            .finish()
    }
}

impl<C: Channel> Outbox<C> {
    /// Samples published through this port.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Full channel name.
    pub fn channel(&self) -> &str {
        &self.channel
    }

    /// Subscribers currently connected to the channel (any process).
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    fn err(&self, what: impl std::fmt::Debug) -> IpcError {
        IpcError::Channel {
            channel: self.channel.clone(),
            what: format!("{what:?}"),
        }
    }

    fn notify(&mut self) -> Result<(), IpcError> {
        self.published += 1;
        self.notifier.notify().map(|_| ()).map_err(|e| self.err(e))
    }

    /// Lets subscribers that connected since the last send receive the history now.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher.update_connections().map_err(|e| self.err(e))
    }
}

impl<C: Channel> Outbox<C>
where
    C::Payload: ZeroCopySend + Sized + Copy + Stamped,
{
    /// Stamps `value` with the publish time and sends a copy of it.
    pub fn publish(&mut self, mut value: C::Payload) -> Result<(), IpcError> {
        value.stamp_mut().publish_time_ns = monotonic_ns();
        self.publisher.send_copy(value).map_err(|e| self.err(e))?;
        self.notify()
    }

    /// Fills a zeroed sample in shared memory and sends it without a copy (for large payloads
    /// such as frames). The publish time is stamped after `fill` returns.
    pub fn publish_in_place(&mut self, fill: impl FnOnce(&mut C::Payload)) -> Result<(), IpcError> {
        let mut sample = self.publisher.loan_uninit().map_err(|e| self.err(e))?;
        let slot: &mut MaybeUninit<C::Payload> = sample.payload_mut();
        // SAFETY: every schema payload is plain integers, floats and arrays of them, for which
        // the all-zero bit pattern is a valid value.
        let value = unsafe {
            std::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
            slot.assume_init_mut()
        };
        fill(value);
        value.stamp_mut().publish_time_ns = monotonic_ns();
        // SAFETY: initialised just above.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|e| self.err(e))?;
        self.notify()
    }
}

impl Outbox<Events> {
    /// Sends one batch: `header` (its `count`, times and publish stamp are filled from `events`).
    pub fn publish_batch(
        &mut self,
        mut header: EventBatchHeader,
        events: &[Event],
    ) -> Result<(), IpcError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(events.len())
            .map_err(|e| self.err(e))?;
        header.count = events.len() as u32;
        if let (Some(first), Some(last)) = (events.first(), events.last()) {
            header.first_time_us = first.t_us;
            header.last_time_us = last.t_us;
            header.stamp.data_time_us = last.t_us;
        }
        header.stamp.publish_time_ns = monotonic_ns();
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(events);
        sample.send().map_err(|e| self.err(e))?;
        self.notify()
    }
}

/// A subscriber on one channel plus the listener a WaitSet sleeps on.
pub struct Inbox<C: Channel> {
    subscriber: Subscriber<Svc, C::Payload, C::Header>,
    listener: Option<Listener<Svc>>,
    channel: String,
    received: std::cell::Cell<u64>,
}

impl<C: Channel> std::fmt::Debug for Inbox<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Inbox")
            .field("channel", &self.channel)
            .field("received", &self.received.get())
            .finish()
    }
}

impl<C: Channel> Inbox<C> {
    /// The listener to attach to a WaitSet (`None` for a busy-polling reader).
    pub fn listener(&self) -> Option<&Listener<Svc>> {
        self.listener.as_ref()
    }

    /// Samples received through this port.
    pub fn received(&self) -> u64 {
        self.received.get()
    }

    /// Full channel name.
    pub fn channel(&self) -> &str {
        &self.channel
    }

    /// Consumes pending wake-up notifications (the samples stay queued).
    pub fn clear_notifications(&self) {
        if let Some(l) = &self.listener {
            let _ = l.try_wait(|_| {});
        }
    }

    fn err(&self, what: impl std::fmt::Debug) -> IpcError {
        IpcError::Channel {
            channel: self.channel.clone(),
            what: format!("{what:?}"),
        }
    }
}

impl<C: Channel> Inbox<C>
where
    C::Payload: ZeroCopySend + Sized + Copy,
{
    /// The next queued sample, copied out of shared memory.
    pub fn receive(&self) -> Result<Option<C::Payload>, IpcError> {
        match self.subscriber.receive().map_err(|e| self.err(e))? {
            Some(sample) => {
                self.received.set(self.received.get() + 1);
                Ok(Some(*sample.payload()))
            }
            None => Ok(None),
        }
    }

    /// Calls `f` on every queued sample, in order; returns how many there were.
    pub fn drain(&self, mut f: impl FnMut(C::Payload)) -> Result<u64, IpcError> {
        let mut n = 0;
        while let Some(v) = self.receive()? {
            n += 1;
            f(v);
        }
        Ok(n)
    }

    /// Calls `f` on the next queued sample in place (no copy; for large payloads).
    pub fn receive_with<R>(&self, f: impl FnOnce(&C::Payload) -> R) -> Result<Option<R>, IpcError> {
        match self.subscriber.receive().map_err(|e| self.err(e))? {
            Some(sample) => {
                self.received.set(self.received.get() + 1);
                Ok(Some(f(sample.payload())))
            }
            None => Ok(None),
        }
    }
}

impl Inbox<Events> {
    /// Calls `f(header, events)` on the next queued batch, in place.
    pub fn receive_batch<R>(
        &self,
        f: impl FnOnce(&EventBatchHeader, &[Event]) -> R,
    ) -> Result<Option<R>, IpcError> {
        match self.subscriber.receive().map_err(|e| self.err(e))? {
            Some(sample) => {
                self.received.set(self.received.get() + 1);
                Ok(Some(f(sample.user_header(), sample.payload())))
            }
            None => Ok(None),
        }
    }
}
