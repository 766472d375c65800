//! Two "hosts" on one machine: a pair of network namespaces with a link
//! between them that delays and drops packets, for the tests and the
//! harness that put robot processes on another host (docs/zenoh.md).
//!
//! The link is a veth pair shaped by `tc netem` where the kernel has netem;
//! where it has not (many VM kernels), it is a pair of TUN devices, one in
//! each namespace, joined by `Wire`: this process copies every IP packet
//! from one to the other after the same delay netem would give it (uniform
//! in delay ± jitter, packets kept in order) and drops each with the loss
//! probability, independently. Either way the processes in the two
//! namespaces talk over a real kernel network stack (TCP retransmissions
//! included); nothing leaves the machine. Everything is removed on drop.

use rand::{Rng, SeedableRng};
use std::net::Ipv4Addr;
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What the link does to each packet, each way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// Mean one-way delay.
    pub delay: Duration,
    /// Uniform spread around it (delay ± jitter).
    pub jitter: Duration,
    /// Probability that a packet is dropped.
    pub loss: f64,
}

/// How the link was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// veth pair with `tc netem` on both ends.
    Netem,
    /// TUN devices joined by this process (`Wire`).
    TunWire,
}

/// Two network namespaces and their link.
pub struct NetPair {
    /// The sim's namespace ("" for this process's own: [`NetPair::to_here`]).
    pub a: String,
    /// The robots' namespace.
    pub b: String,
    /// `a`'s address on the link.
    pub addr_a: Ipv4Addr,
    /// `b`'s address on the link.
    pub addr_b: Ipv4Addr,
    /// How the link was made.
    pub kind: Kind,
    wire: Option<Wire>,
    dev: String,
}

/// `ip -n NS ARGS`, or `ip ARGS` in this process's namespace (`ns` "").
fn ip_in(ns: &str, args: &[&str]) -> Result<(), String> {
    if ns.is_empty() {
        ip(args)
    } else {
        let mut all = vec!["-n", ns];
        all.extend_from_slice(args);
        ip(&all)
    }
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

static PAIRS: AtomicU64 = AtomicU64::new(0);

impl NetPair {
    /// Creates namespaces `gsw<pid>_<n>a` and `…b` (needs root, or
    /// CAP_NET_ADMIN and CAP_SYS_ADMIN), addresses 10.77.0.1 and 10.77.0.2,
    /// and the shaped link between them. An error says why it could not
    /// (then nothing is left behind).
    pub fn create(shape: Shape, seed: u64) -> Result<NetPair, String> {
        Self::make(false, shape, seed)
    }

    /// As [`NetPair::create`], with this process's own namespace as `a`
    /// (`a` is ""): only the robots' side is another "host".
    pub fn to_here(shape: Shape, seed: u64) -> Result<NetPair, String> {
        Self::make(true, shape, seed)
    }

    fn make(here: bool, shape: Shape, seed: u64) -> Result<NetPair, String> {
        let n = PAIRS.fetch_add(1, Ordering::Relaxed);
        let tag = format!("gsw{}_{n}", std::process::id());
        let mut pair = NetPair {
            a: if here { String::new() } else { format!("{tag}a") },
            b: format!("{tag}b"),
            addr_a: Ipv4Addr::new(10, 77, 0, 1),
            addr_b: Ipv4Addr::new(10, 77, 0, 2),
            kind: Kind::Netem,
            wire: None,
            // interface names: at most 15 bytes, unique on the machine
            dev: format!("gs{}x{n}", std::process::id() % 10_000_000),
        };
        if !here {
            if let Err(e) = ip(&["netns", "add", &pair.a]) {
                pair.a.clear();
                pair.b.clear();
                return Err(e);
            }
        }
        // from here on, Drop removes whatever was made
        if let Err(e) = ip(&["netns", "add", &pair.b]) {
            pair.b.clear();
            return Err(e);
        }
        for ns in [&pair.a, &pair.b] {
            if !ns.is_empty() {
                ip_in(ns, &["link", "set", "lo", "up"])?;
            }
        }
        if pair.veth_netem(shape).is_err() {
            // no netem: the same shape in this process, over TUN devices
            let _ = ip_in(&pair.a, &["link", "del", &pair.dev]);
            pair.kind = Kind::TunWire;
            pair.wire = Some(Wire::start(&pair, shape, seed)?);
        }
        Ok(pair)
    }

    fn veth_netem(&self, shape: Shape) -> Result<(), String> {
        let dev = self.dev.as_str();
        let mut add = vec!["link", "add", dev];
        if !self.a.is_empty() {
            add.extend_from_slice(&["netns", &self.a]);
        }
        add.extend_from_slice(&["type", "veth", "peer", "name", dev, "netns", &self.b]);
        ip(&add)?;
        for (ns, addr) in [(&self.a, self.addr_a), (&self.b, self.addr_b)] {
            ip_in(ns, &["addr", "add", &format!("{addr}/24"), "dev", dev])?;
            ip_in(ns, &["link", "set", dev, "up"])?;
            let mut tc = Command::new("ip");
            if !ns.is_empty() {
                tc.args(["netns", "exec", ns]);
            }
            let out = tc
                .args(["tc", "qdisc", "add", "dev", dev, "root", "netem"])
                .args([
                    "delay",
                    &format!("{}us", shape.delay.as_micros()),
                    &format!("{}us", shape.jitter.as_micros()),
                    "loss",
                    &format!("{}%", shape.loss * 100.0),
                ])
                .output()
                .map_err(|e| format!("tc: {e}"))?;
            if !out.status.success() {
                return Err(format!("tc netem: {}", String::from_utf8_lossy(&out.stderr).trim()));
            }
        }
        Ok(())
    }

    /// A command that runs `program` inside namespace `ns` (`ip netns
    /// exec`; the process keeps its pid: ip execs it).
    pub fn command(ns: &str, program: &std::path::Path) -> Command {
        if ns.is_empty() {
            return Command::new(program);
        }
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns]).arg(program);
        c
    }

    /// Packets the wire carried and dropped so far, both ways (zero for
    /// netem, which counts them itself).
    pub fn wire_counts(&self) -> (u64, u64) {
        self.wire.as_ref().map_or((0, 0), |w| {
            (w.carried.load(Ordering::Relaxed), w.dropped.load(Ordering::Relaxed))
        })
    }
}

impl Drop for NetPair {
    fn drop(&mut self) {
        if let Some(w) = self.wire.take() {
            w.stop.store(true, Ordering::Relaxed);
            // the devices go first: a reader blocked on one gets an error and
            // ends, its writer with it, and their file descriptors close (an
            // open TUN device would keep its namespace alive)
            for ns in [&self.a, &self.b] {
                let _ = ip_in(ns, &["link", "del", &self.dev]);
            }
        }
        if self.a.is_empty() {
            // the root end of a veth pair goes with its peer; a TUN device
            // goes when the wire's file descriptors close (this process)
            let _ = ip(&["link", "del", &self.dev]);
        } else {
            let _ = ip(&["netns", "del", &self.a]);
        }
        if !self.b.is_empty() {
            let _ = ip(&["netns", "del", &self.b]);
        }
    }
}

/// The TUN link: two devices and four threads (a reader and a writer each
/// way).
struct Wire {
    stop: Arc<AtomicBool>,
    carried: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
}

fn tun_in(ns: &str, dev: &str, addr: Ipv4Addr, peer: Ipv4Addr) -> Result<tun_rs::SyncDevice, String> {
    let file = if ns.is_empty() {
        None
    } else {
        Some(std::fs::File::open(format!("/run/netns/{ns}")).map_err(|e| format!("netns {ns}: {e}"))?)
    };
    // a thread of its own enters the namespace, so that the device is made there
    std::thread::scope(|s| {
        s.spawn(|| {
            if let Some(file) = &file {
                rustix::thread::move_into_link_name_space(
                    std::os::fd::AsFd::as_fd(file),
                    Some(rustix::thread::LinkNameSpaceType::Network),
                )
                .map_err(|e| format!("setns {ns}: {e}"))?;
            }
            tun_rs::DeviceBuilder::new()
                .name(dev)
                .mtu(1500)
                .ipv4(addr, 32, Some(peer))
                .build_sync()
                .map_err(|e| format!("TUN device in {ns}: {e}"))
        })
        .join()
        .map_err(|_| "TUN thread panicked".to_string())?
    })
}

impl Wire {
    fn start(pair: &NetPair, shape: Shape, seed: u64) -> Result<Wire, String> {
        let a = Arc::new(tun_in(&pair.a, &pair.dev, pair.addr_a, pair.addr_b)?);
        let b = Arc::new(tun_in(&pair.b, &pair.dev, pair.addr_b, pair.addr_a)?);
        let w = Wire {
            stop: Arc::new(AtomicBool::new(false)),
            carried: Arc::new(AtomicU64::new(0)),
            dropped: Arc::new(AtomicU64::new(0)),
        };
        for (k, (from, to)) in [(a.clone(), b.clone()), (b, a)].into_iter().enumerate() {
            let (tx, rx) = std::sync::mpsc::channel::<(Instant, Vec<u8>)>();
            let (stop, carried, dropped) = (w.stop.clone(), w.carried.clone(), w.dropped.clone());
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ (k as u64 + 1));
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 65536];
                let mut last = Instant::now();
                while !stop.load(Ordering::Relaxed) {
                    let Ok(n) = from.recv(&mut buf) else {
                        return;
                    };
                    if rng.random::<f64>() < shape.loss {
                        dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    let spread = shape.jitter.as_secs_f64();
                    let d = shape.delay.as_secs_f64() + spread * (2.0 * rng.random::<f64>() - 1.0);
                    // in order: never before the packet ahead of it
                    let at = (Instant::now() + Duration::from_secs_f64(d.max(0.0))).max(last);
                    last = at;
                    carried.fetch_add(1, Ordering::Relaxed);
                    if tx.send((at, buf[..n].to_vec())).is_err() {
                        return;
                    }
                }
            });
            let stop = w.stop.clone();
            std::thread::spawn(move || {
                while let Ok((at, packet)) = rx.recv() {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    let now = Instant::now();
                    if at > now {
                        std::thread::sleep(at - now);
                    }
                    let _ = to.send(&packet);
                }
            });
        }
        Ok(w)
    }
}

/// Whether this process may create network namespaces (tries one).
pub fn available() -> Result<(), String> {
    let name = format!("gsw{}_probe", std::process::id());
    ip(&["netns", "add", &name])?;
    let _ = ip(&["netns", "del", &name]);
    Ok(())
}
