//! A one-way stream of large fixed-size samples in iceoryx2 shared memory: how camera frames
//! travel from the world-server to the localizer on the camera's host (thesis 3.6.1), whatever
//! transport the rest of the fleet uses.
//!
//! Not a mailbox: no postcard, no envelope, no queue. A sample is a byte slice of at most
//! `max_len` bytes (a frame's `#[repr(C)]` header and its RGB8 pixels, `localizer::frame`), the
//! publisher copies it into a loaned shared-memory sample, and the subscriber reads it in place.
//! Safe overflow is on: a subscriber that falls behind loses the oldest samples, never blocks
//! the publisher (a camera does not wait for its reader), and [`SampleSubscriber::wait_latest`]
//! hands over only the newest sample it holds.
//!
//! Services: `{fleet}/{stream}/samples` (publish-subscribe `[u8]`) and `{fleet}/{stream}/wake`
//! (event, notified after every sample), so the stream of one fleet never meets another's.

use std::time::Duration;

use ::iceoryx2::node::Node;
use ::iceoryx2::port::listener::Listener;
use ::iceoryx2::port::notifier::Notifier;
use ::iceoryx2::port::publisher::Publisher;
use ::iceoryx2::port::subscriber::Subscriber;
use ::iceoryx2::prelude::ipc_threadsafe;
use ::iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use ::iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::iceoryx2::{create_node, init_iceoryx2_logging, service_name, Iceoryx2Error};

type Svc = ipc_threadsafe::Service;

/// Samples a subscriber keeps before the oldest is overwritten.
const BUFFER: usize = 2;

fn samples_service(fleet: &str, stream: &str) -> String {
    format!("{fleet}/{stream}/samples")
}

fn wake_service(fleet: &str, stream: &str) -> String {
    format!("{fleet}/{stream}/wake")
}

/// A stream's two services: the samples and their wake event.
type Services = (PubSubFactory<Svc, [u8], ()>, EventFactory<Svc>);

fn open_services(node: &Node<Svc>, fleet: &str, stream: &str) -> Result<Services, Iceoryx2Error> {
    let name = samples_service(fleet, stream);
    let samples = node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<[u8]>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(BUFFER)
        .subscriber_max_borrowed_samples(BUFFER)
        .max_publishers(2)
        .max_subscribers(2)
        .max_nodes(4)
        .open_or_create()
        .map_err(|e| Iceoryx2Error::Service { service: name.clone(), reason: format!("{e:?}") })?;
    let name = wake_service(fleet, stream);
    let wake = node
        .service_builder(&service_name(&name)?)
        .event()
        .max_notifiers(2)
        .max_listeners(2)
        .max_nodes(4)
        .open_or_create()
        .map_err(|e| Iceoryx2Error::Service { service: name.clone(), reason: format!("{e:?}") })?;
    Ok((samples, wake))
}

/// The writing end of a stream.
#[derive(Debug)]
pub struct SamplePublisher {
    stream: String,
    max_len: usize,
    // Field order is drop order: ports before their services, services before the node.
    publisher: Publisher<Svc, [u8], ()>,
    notifier: Notifier<Svc>,
    _samples: PubSubFactory<Svc, [u8], ()>,
    _wake: EventFactory<Svc>,
    _node: Node<Svc>,
}

impl SamplePublisher {
    /// Opens (or creates) the stream `stream` of fleet `fleet` for samples of up to `max_len`
    /// bytes.
    ///
    /// # Errors
    /// An invalid name, or iceoryx2 refusing the node, service or ports.
    pub fn open(fleet: &str, stream: &str, max_len: usize) -> Result<SamplePublisher, Iceoryx2Error> {
        init_iceoryx2_logging();
        let node = create_node(&format!("{stream}-publisher"))?;
        let (samples, wake) = open_services(&node, fleet, stream)?;
        let name = samples_service(fleet, stream);
        let publisher = samples
            .publisher_builder()
            .initial_max_slice_len(max_len)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| Iceoryx2Error::Port { port: "publisher", service: name.clone(), reason: format!("{e:?}") })?;
        let notifier = wake.notifier_builder().create().map_err(|e| Iceoryx2Error::Port {
            port: "notifier",
            service: wake_service(fleet, stream),
            reason: format!("{e:?}"),
        })?;
        Ok(SamplePublisher { stream: name, max_len, publisher, notifier, _samples: samples, _wake: wake, _node: node })
    }

    /// Publishes one sample of `len` bytes, written by `fill` into the shared-memory sample
    /// (zeroed first), and wakes the subscriber.
    ///
    /// # Errors
    /// [`Iceoryx2Error::PayloadTooLarge`] above `max_len`, or a failed loan or send.
    pub fn publish(&self, len: usize, fill: impl FnOnce(&mut [u8])) -> Result<(), Iceoryx2Error> {
        if len > self.max_len {
            return Err(Iceoryx2Error::PayloadTooLarge { size: len, limit: self.max_len });
        }
        let failed = |reason: String| Iceoryx2Error::SendFailed { endpoint: self.stream.clone(), reason };
        let mut sample = self.publisher.loan_slice(len).map_err(|e| failed(format!("{e:?}")))?;
        fill(sample.payload_mut());
        sample.send().map_err(|e| failed(format!("{e:?}")))?;
        self.notifier.notify().map_err(|e| failed(format!("{e:?}")))?;
        Ok(())
    }
}

/// The reading end of a stream.
#[derive(Debug)]
pub struct SampleSubscriber {
    subscriber: Subscriber<Svc, [u8], ()>,
    listener: Listener<Svc>,
    _samples: PubSubFactory<Svc, [u8], ()>,
    _wake: EventFactory<Svc>,
    _node: Node<Svc>,
}

impl SampleSubscriber {
    /// Opens (or creates) the stream `stream` of fleet `fleet`.
    ///
    /// # Errors
    /// An invalid name, or iceoryx2 refusing the node, service or ports.
    pub fn open(fleet: &str, stream: &str) -> Result<SampleSubscriber, Iceoryx2Error> {
        init_iceoryx2_logging();
        let node = create_node(&format!("{stream}-subscriber"))?;
        let (samples, wake) = open_services(&node, fleet, stream)?;
        let subscriber = samples.subscriber_builder().create().map_err(|e| Iceoryx2Error::Port {
            port: "subscriber",
            service: samples_service(fleet, stream),
            reason: format!("{e:?}"),
        })?;
        let listener = wake.listener_builder().create().map_err(|e| Iceoryx2Error::Port {
            port: "listener",
            service: wake_service(fleet, stream),
            reason: format!("{e:?}"),
        })?;
        Ok(SampleSubscriber { subscriber, listener, _samples: samples, _wake: wake, _node: node })
    }

    /// Waits up to `timeout` for a sample and hands the newest one held to `read`, in place;
    /// older ones are dropped unread. `None` if none came.
    ///
    /// # Errors
    /// iceoryx2 failing to wait or receive.
    pub fn wait_latest<R>(&self, timeout: Duration, read: impl FnOnce(&[u8]) -> R) -> Result<Option<R>, Iceoryx2Error> {
        let failed = |reason: String| Iceoryx2Error::Service { service: "camera samples".into(), reason };
        let mut latest = self.subscriber.receive().map_err(|e| failed(format!("{e:?}")))?;
        if latest.is_none() {
            // Woken by a notification, or by the timeout.
            let _ = self.listener.timed_wait(|_| {}, timeout).map_err(|e| failed(format!("{e:?}")))?;
            latest = self.subscriber.receive().map_err(|e| failed(format!("{e:?}")))?;
        } else {
            // Clear notifications of samples already here, so the next wait waits.
            let _ = self.listener.try_wait(|_| {});
        }
        let Some(mut sample) = latest else { return Ok(None) };
        while let Some(newer) = self.subscriber.receive().map_err(|e| failed(format!("{e:?}")))? {
            sample = newer;
        }
        Ok(Some(read(sample.payload())))
    }
}
