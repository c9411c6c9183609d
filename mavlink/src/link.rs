//! The MAVLink connection (the `mavlink` crate): UDP in or out, TCP out,
//! read with a short timeout so the bridge's loop also sends its TIMESYNC
//! requests and heartbeats and sees a stop request.

use std::time::Duration;

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA, TIMESYNC_DATA,
};
use mavlink::error::MessageReadError;
use mavlink::{Connectable, Connection, MavConnection, MavHeader, UdpConfig, UdpMode};

/// How long one [`Link::recv`] waits for a message.
pub const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// Our component id: an onboard (companion) computer.
const COMPONENT_ID: u8 = 191;

/// The link could not be opened or used.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The URL is not one the bridge opens.
    #[error("mavlink.url {0:?} is not udpin:ADDR:PORT, udpout:ADDR:PORT or tcpout:ADDR:PORT")]
    Url(String),
    /// Binding, connecting or reading failed.
    #[error("MAVLink link {url}")]
    Io {
        /// The link.
        url: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Sending failed.
    #[error("cannot send on MAVLink link {url}: {message}")]
    Send {
        /// The link.
        url: String,
        /// The `mavlink` crate's error.
        message: String,
    },
}

/// An open MAVLink connection.
pub struct Link {
    url: String,
    conn: Connection<MavMessage>,
    /// Our header: the autopilot's system once known, our component.
    header: std::cell::Cell<MavHeader>,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link").field("url", &self.url).finish()
    }
}

/// What one read gave.
#[derive(Debug)]
pub enum Received {
    /// A message.
    Message(MavHeader, Box<MavMessage>),
    /// Nothing within [`READ_TIMEOUT`].
    Nothing,
    /// Bytes that are no message of the common dialect (counted, skipped).
    Unparsed,
}

impl Link {
    /// Opens `url` (`mavlink.url`).
    pub fn open(url: &str) -> Result<Link, LinkError> {
        let io = |source| LinkError::Io {
            url: url.to_owned(),
            source,
        };
        let (scheme, addr) = url
            .split_once(':')
            .ok_or_else(|| LinkError::Url(url.to_owned()))?;
        let conn = match scheme {
            "udpin" | "udpout" => {
                let mode = if scheme == "udpin" {
                    UdpMode::Udpin
                } else {
                    UdpMode::Udpout
                };
                UdpConfig::new(addr.to_owned(), mode)
                    .read_timeout(READ_TIMEOUT)
                    .connect::<MavMessage>()
                    .map_err(io)?
            }
            // The crate's TCP client reads with a 100 ms timeout.
            "tcpout" => mavlink::connect::<MavMessage>(url).map_err(io)?,
            _ => return Err(LinkError::Url(url.to_owned())),
        };
        Ok(Link {
            url: url.to_owned(),
            conn,
            header: std::cell::Cell::new(MavHeader {
                system_id: 1,
                component_id: COMPONENT_ID,
                sequence: 0,
            }),
        })
    }

    /// The URL it was opened with.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The next message, waiting at most [`READ_TIMEOUT`] (TCP: 100 ms).
    pub fn recv(&self) -> Result<Received, LinkError> {
        match self.conn.recv() {
            Ok((h, m)) => Ok(Received::Message(h, Box::new(m))),
            Err(MessageReadError::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Ok(Received::Nothing)
            }
            Err(MessageReadError::Io(source)) => Err(LinkError::Io {
                url: self.url.clone(),
                source,
            }),
            Err(MessageReadError::Parse(_)) => Ok(Received::Unparsed),
        }
    }

    /// Sends as the autopilot's system (`system`), our component. On
    /// `udpin` nothing can be sent before the first message arrived.
    pub fn send(&self, system: u8, msg: &MavMessage) -> Result<(), LinkError> {
        let mut h = self.header.get();
        h.system_id = u32::from(system.max(1));
        h.sequence = h.sequence.wrapping_add(1);
        self.header.set(h);
        self.conn
            .send(&h, msg)
            .map(|_| ())
            .map_err(|e| LinkError::Send {
                url: self.url.clone(),
                message: e.to_string(),
            })
    }
}

/// Our heartbeat: an onboard controller, no autopilot.
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A TIMESYNC message (`tc1` = 0: a request).
pub fn timesync(tc1: i64, ts1: i64) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA { tc1, ts1 })
}
