//! One hop of an RGB frame from a producer thread to a consumer thread:
//! through iceoryx2 (the `frames` service exactly as the stages open it),
//! through a Unix domain stream socket, and an in-process `memcpy` (the
//! floor of any copying transport).
//!
//! What a hop includes is the same for all three. The producer stamps the
//! send time and touches one byte per 4 KiB page of the frame (a producer
//! renders or decodes in place; the touch keeps the pages really written
//! without charging the transport for the producer's own work); the
//! transport moves it; the consumer wakes, touches one byte per page, checks
//! the sequence number and stamps the receive time. For iceoryx2 that is
//! loan → write → send → notify → wake → receive → read; for the socket the
//! frame is copied into and out of the kernel; for `memcpy` it is copied
//! once.
//!
//! *Full rate*: the next frame is sent as soon as the previous one was read
//! (closed loop, so no queueing inflates the numbers). *Paced*: frames leave
//! on a fixed period (30 Hz), so every hop starts from a sleeping consumer.

use std::io::{Read, Write};
use std::mem::MaybeUninit;
use std::os::unix::net::UnixStream;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use hde_config::Config;
use hde_daemon::ipc;
use hde_shm_types::{monotonic_ns, open, FrameHeader, FrameMeta, PixelFormat, ServiceNames};
use serde::Serialize;

use crate::measure::{process_cpu_ns, Distribution};

/// Page size used for touching frames.
const PAGE: usize = 4096;

/// Which transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    /// iceoryx2 pub-sub + event, zero-copy.
    Iceoryx2,
    /// The same iceoryx2 hop with no page of the frame touched by either
    /// side (only the header is written and read), as the crop stage reads
    /// just the header and the box's pixels: the transport's own cost,
    /// without the page faults and TLB misses of the frame's pages.
    #[serde(rename = "iceoryx2-header-only")]
    Iceoryx2HeaderOnly,
    /// Unix domain stream socket.
    Socket,
    /// One `memcpy` in one thread.
    Memcpy,
}

/// One measured configuration.
#[derive(Debug, Clone, Serialize)]
pub struct HopResult {
    /// Transport.
    pub transport: Transport,
    /// Frame label (`720p`, `1080p`).
    pub frame: String,
    /// Frame bytes.
    pub bytes: usize,
    /// Send period in µs; 0 = full rate.
    pub period_us: u64,
    /// Hops measured.
    pub hops: usize,
    /// Latency distribution, µs.
    pub latency_us: Distribution,
    /// Process CPU time per hop (both threads), µs.
    pub cpu_us_per_hop: f64,
    /// The measured latencies, µs.
    #[serde(skip)]
    pub samples_us: Vec<f64>,
}

/// A hop benchmark failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// iceoryx2 set-up or transfer.
    #[error("iceoryx2: {0}")]
    Iceoryx(String),
    /// Socket I/O.
    #[error("socket: {0}")]
    Socket(#[from] std::io::Error),
    /// The consumer saw another frame than the one sent.
    #[error("consumer read seq {got}, expected {want}")]
    Sequence {
        /// Read.
        got: u64,
        /// Sent.
        want: u64,
    },
    /// A thread died.
    #[error("{0} thread failed")]
    Thread(&'static str),
}

fn iox<E: std::fmt::Debug>(e: E) -> TransportError {
    TransportError::Iceoryx(format!("{e:?}"))
}

/// Touches one byte per page (and the last byte) of `buf`, writing `v`.
fn touch_write(buf: &mut [u8], v: u8) {
    for i in (0..buf.len()).step_by(PAGE) {
        buf[i] = v;
    }
    if let Some(last) = buf.last_mut() {
        *last = v;
    }
}

/// Reads one byte per page (and the last byte) of `buf`.
fn touch_read(buf: &[u8]) -> u64 {
    let mut s = 0u64;
    for i in (0..buf.len()).step_by(PAGE) {
        s += u64::from(buf[i]);
    }
    s + buf.last().map_or(0, |&b| u64::from(b))
}

/// Sleeps until `deadline` (paced mode).
fn pace(deadline: Instant) {
    let now = Instant::now();
    if deadline > now {
        std::thread::sleep(deadline - now);
    }
}

/// Measures every transport in `transports` for `hops` hops each, in
/// `rounds` interleaved rounds (A B C A B C …), so a slow spell of a shared
/// machine hits all of them alike instead of one; each round starts with
/// `warmup` unrecorded hops. `period` `None` = full rate.
#[allow(clippy::too_many_arguments)]
pub fn measure_interleaved(
    transports: &[Transport],
    label: &str,
    size: (u32, u32),
    hops: usize,
    warmup: usize,
    period: Option<Duration>,
    prefix: &str,
    rounds: usize,
) -> Result<Vec<HopResult>, TransportError> {
    let rounds = rounds.clamp(1, hops.max(1));
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); transports.len()];
    let mut cpu_ns = vec![0u64; transports.len()];
    for r in 0..rounds {
        let n = hops / rounds + usize::from(r < hops % rounds);
        for (k, &t) in transports.iter().enumerate() {
            let cpu0 = process_cpu_ns();
            let lat = hops_of(t, size, n + warmup, period, &format!("{prefix}r{r}k{k}"))?;
            cpu_ns[k] += process_cpu_ns().saturating_sub(cpu0);
            samples[k].extend(lat[warmup..].iter().map(|&ns| ns as f64 / 1e3));
        }
    }
    let sent = (hops + rounds * warmup).max(1) as f64;
    Ok(transports
        .iter()
        .zip(samples)
        .zip(cpu_ns)
        .map(|((&t, samples_us), cpu)| HopResult {
            transport: t,
            frame: label.to_owned(),
            bytes: size.0 as usize * size.1 as usize * 3,
            period_us: period.map_or(0, |p| p.as_micros() as u64),
            hops: samples_us.len(),
            latency_us: Distribution::of(&samples_us),
            cpu_us_per_hop: cpu as f64 / 1e3 / sent,
            samples_us,
        })
        .collect())
}

/// Measures `hops` hops of one transport after `warmup` unrecorded ones.
pub fn measure(
    transport: Transport,
    label: &str,
    size: (u32, u32),
    hops: usize,
    warmup: usize,
    period: Option<Duration>,
    prefix: &str,
) -> Result<HopResult, TransportError> {
    let mut r = measure_interleaved(&[transport], label, size, hops, warmup, period, prefix, 1)?;
    r.pop().ok_or(TransportError::Thread("producer"))
}

/// `total` hops of `transport`; latencies in ns.
fn hops_of(
    transport: Transport,
    (width, height): (u32, u32),
    total: usize,
    period: Option<Duration>,
    prefix: &str,
) -> Result<Vec<u64>, TransportError> {
    let bytes = width as usize * height as usize * 3;
    Ok(match transport {
        Transport::Iceoryx2 | Transport::Iceoryx2HeaderOnly => {
            let touch = transport == Transport::Iceoryx2;
            let lat = iceoryx2_hops((width, height), total, period, prefix, touch);
            crate::measure::remove_domain(&config(prefix).instance.iceoryx2_prefix);
            lat?
        }
        Transport::Socket => socket_hops(bytes, total, period)?,
        Transport::Memcpy => memcpy_hops(bytes, total, period),
    })
}

fn config(prefix: &str) -> Config {
    let mut cfg = Config::default();
    cfg.instance.prefix = prefix.to_owned();
    cfg.instance.iceoryx2_prefix = format!("{prefix}_");
    cfg
}

fn iceoryx2_hops(
    (width, height): (u32, u32),
    total: usize,
    period: Option<Duration>,
    prefix: &str,
    touch: bool,
) -> Result<Vec<u64>, TransportError> {
    let bytes = width as usize * height as usize * 3;
    let cfg = config(prefix);
    let names = ServiceNames::new(prefix).map_err(iox)?;
    let service = names.frames();
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let (ack_tx, ack_rx) = mpsc::channel::<u64>();
    let consumer = {
        let cfg = cfg.clone();
        let service = service.clone();
        std::thread::spawn(move || -> Result<Vec<u64>, TransportError> {
            let node = ipc::node(&cfg, "bench-consumer").map_err(iox)?;
            let input =
                ipc::input_slice::<u8, FrameHeader>(&node, &service, &open::FRAMES).map_err(iox)?;
            let _ = ready_tx.send(());
            let mut lat = Vec::with_capacity(total);
            while lat.len() < total {
                open::wait_for_events(&input.listener, Duration::from_secs(5)).map_err(iox)?;
                while let Some(sample) = input.sub.receive().map_err(iox)? {
                    let h = *sample.user_header();
                    if touch {
                        let _ = touch_read(sample.payload());
                    }
                    let now = monotonic_ns();
                    if h.meta.seq != lat.len() as u64 {
                        return Err(TransportError::Sequence {
                            got: h.meta.seq,
                            want: lat.len() as u64,
                        });
                    }
                    lat.push(now.saturating_sub(h.meta.capture_ns));
                    drop(sample);
                    let _ = ack_tx.send(h.meta.seq);
                }
            }
            Ok(lat)
        })
    };
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .map_err(|_| TransportError::Thread("consumer"))?;
    let node = ipc::node(&cfg, "bench-producer").map_err(iox)?;
    let out =
        ipc::output_slice::<u8, FrameHeader>(&node, &service, &open::FRAMES, bytes).map_err(iox)?;
    let start = Instant::now();
    for seq in 0..total as u64 {
        if let Some(p) = period {
            pace(start + p * seq as u32);
        }
        let t0 = monotonic_ns();
        let mut sample = out.publisher.loan_slice_uninit(bytes).map_err(iox)?;
        // SAFETY: `u8` has no invalid bit patterns and every byte of the
        // shared-memory segment is initialised memory (zero-filled by the
        // kernel when mapped, then written by earlier samples); a producer
        // writes the frame in place, which `touch_write` stands in for.
        let payload: &mut [u8] =
            unsafe { &mut *(sample.payload_mut() as *mut [MaybeUninit<u8>] as *mut [u8]) };
        if touch {
            touch_write(payload, seq as u8);
        }
        // SAFETY: as above, every byte of the payload is initialised memory.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = FrameHeader {
            meta: FrameMeta {
                seq,
                capture_ns: t0,
                ..Default::default()
            },
            width,
            height,
            stride: width * 3,
            format: PixelFormat::Rgb8 as u32,
        };
        sample.send().map_err(iox)?;
        out.notify();
        if period.is_none() {
            ack_rx
                .recv_timeout(Duration::from_secs(5))
                .map_err(|_| TransportError::Thread("consumer"))?;
        }
    }
    let lat = consumer
        .join()
        .map_err(|_| TransportError::Thread("consumer"))??;
    Ok(lat)
}

fn socket_hops(
    bytes: usize,
    total: usize,
    period: Option<Duration>,
) -> Result<Vec<u64>, TransportError> {
    let (mut tx, mut rx) = UnixStream::pair()?;
    let (ack_tx, ack_rx) = mpsc::channel::<u64>();
    let consumer = std::thread::spawn(move || -> Result<Vec<u64>, TransportError> {
        let mut buf = vec![0u8; bytes];
        let mut head = [0u8; 16];
        let mut lat = Vec::with_capacity(total);
        for want in 0..total as u64 {
            rx.read_exact(&mut head)?;
            rx.read_exact(&mut buf)?;
            let _ = touch_read(&buf);
            let now = monotonic_ns();
            let seq = u64::from_le_bytes(head[..8].try_into().unwrap_or_default());
            let t0 = u64::from_le_bytes(head[8..].try_into().unwrap_or_default());
            if seq != want {
                return Err(TransportError::Sequence { got: seq, want });
            }
            lat.push(now.saturating_sub(t0));
            let _ = ack_tx.send(seq);
        }
        Ok(lat)
    });
    let mut frame = vec![0u8; bytes];
    let start = Instant::now();
    for seq in 0..total as u64 {
        if let Some(p) = period {
            pace(start + p * seq as u32);
        }
        let t0 = monotonic_ns();
        touch_write(&mut frame, seq as u8);
        let mut head = [0u8; 16];
        head[..8].copy_from_slice(&seq.to_le_bytes());
        head[8..].copy_from_slice(&t0.to_le_bytes());
        tx.write_all(&head)?;
        tx.write_all(&frame)?;
        if period.is_none() {
            ack_rx
                .recv_timeout(Duration::from_secs(5))
                .map_err(|_| TransportError::Thread("consumer"))?;
        }
    }
    consumer
        .join()
        .map_err(|_| TransportError::Thread("consumer"))?
}

fn memcpy_hops(bytes: usize, total: usize, period: Option<Duration>) -> Vec<u64> {
    let mut src = vec![0u8; bytes];
    let mut dst = vec![0u8; bytes];
    let mut lat = Vec::with_capacity(total);
    let start = Instant::now();
    for seq in 0..total as u64 {
        if let Some(p) = period {
            pace(start + p * seq as u32);
        }
        let t0 = monotonic_ns();
        touch_write(&mut src, seq as u8);
        dst.copy_from_slice(&src);
        std::hint::black_box(touch_read(std::hint::black_box(&dst)));
        lat.push(monotonic_ns() - t0);
    }
    lat
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prefix(tag: &str) -> String {
        format!("hdebench{}{tag}", std::process::id())
    }

    #[test]
    fn every_transport_delivers_every_frame_in_order() {
        for t in [
            Transport::Iceoryx2,
            Transport::Iceoryx2HeaderOnly,
            Transport::Socket,
            Transport::Memcpy,
        ] {
            let r = measure(t, "small", (64, 48), 20, 2, None, &prefix("a")).unwrap();
            assert_eq!(r.hops, 20);
            assert_eq!(r.latency_us.n, 20);
            assert!(r.latency_us.p50 > 0.0 && r.latency_us.max >= r.latency_us.p99);
            assert!(r.cpu_us_per_hop > 0.0);
        }
        let paced = measure(
            Transport::Iceoryx2,
            "small",
            (64, 48),
            5,
            1,
            Some(Duration::from_millis(5)),
            &prefix("b"),
        )
        .unwrap();
        assert_eq!((paced.latency_us.n, paced.period_us), (5, 5000));
        let all = measure_interleaved(
            &[Transport::Iceoryx2, Transport::Memcpy],
            "small",
            (64, 48),
            10,
            1,
            None,
            &prefix("c"),
            3,
        )
        .unwrap();
        assert_eq!(all.len(), 2);
        assert!(all.iter().all(|r| r.hops == 10 && r.latency_us.n == 10));
    }
}
