//! `bare`: the fan-out/fan-in of the real loop over the same iceoryx2
//! services — one state sample to every process, one command sample back
//! from each — with no law, no validation, no physics and no logging: the
//! transport's floor. Two ways to wake: `bare` with iceoryx2's datagram
//! events (one `notify` per listener: P system calls to wake P processes,
//! and the sim woken once per answer), `bare-futex` with the loop's own
//! doorbell (one call wakes every process; the last answer wakes the sim).

use crate::Measured;
use anyhow::{anyhow, Context, Result};
use gyroswarm_law::Command;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use robot_process::controller::codec::from_record;
use robot_process::controller::group::{fill_loan, CommandSink};
use robot_process::transport::{self, err, Doorbell, Ipc, Limits, Services};
use serde::{Deserialize, Serialize};
use shared_types::{CommandHeader, CommandSample, RobotSample, StateHeader, CMD_HELLO, STATE_STOP};
use sim_process::sources::ipc::{unique_prefix, unreachable_sample, wait_until, FileDescriptorSet, Pacer};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{ExitCode, Stdio};
use std::time::{Duration, Instant};

/// How bare's processes wake each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Wakeup {
    /// iceoryx2 0.10's datagram events (`bare`).
    Events,
    /// The loop's doorbell, a shared futex per direction (`bare-futex`).
    Futex,
}

/// What a bare child serves.
#[derive(Debug, Serialize, Deserialize)]
struct ChildConfig {
    prefix: String,
    first: u32,
    count: u32,
    processes: usize,
    robots: usize,
    wakeup: Wakeup,
}

/// The sim's side of the wake-ups. (one per process, made once: the size of a
/// variant does not matter)
#[allow(clippy::large_enum_variant)]
enum SimWake {
    Events {
        notifier: Notifier<Ipc>,
        listener: Listener<Ipc>,
        waiter: FileDescriptorSet,
    },
    Futex(Doorbell),
}

impl SimWake {
    /// Before a state is sent: `procs` answers will be expected.
    fn expect(&self, procs: usize) {
        if let SimWake::Futex(b) = self {
            b.expect(procs);
        }
    }

    /// A state is out: wake the children.
    fn ring(&self) -> Result<()> {
        match self {
            SimWake::Events { notifier, .. } => {
                notifier.notify().map_err(err("notify"))?;
            }
            SimWake::Futex(b) => {
                b.ring_state();
            }
        }
        Ok(())
    }

    /// What the answers' count is before a read of the samples.
    fn seen(&self) -> u32 {
        match self {
            SimWake::Events { .. } => 0,
            SimWake::Futex(b) => b.answers(),
        }
    }

    /// Sleeps until an answer (events) or the last expected answer
    /// (futex), or `deadline`.
    fn wait(&self, seen: u32, deadline: Instant) {
        match self {
            SimWake::Events { listener, waiter, .. } => wait_until(listener, waiter, deadline),
            SimWake::Futex(b) => b.wait_answers(seen, deadline),
        }
    }
}

/// A child's side of the wake-ups. (one per process, made once: the size of a
/// variant does not matter)
#[allow(clippy::large_enum_variant)]
enum ChildWake {
    Events {
        listener: Listener<Ipc>,
        notifier: Notifier<Ipc>,
    },
    Futex(Doorbell),
}

impl ChildWake {
    fn seen(&self) -> u32 {
        match self {
            ChildWake::Events { .. } => 0,
            ChildWake::Futex(b) => b.states(),
        }
    }

    /// Sleeps until a state is published or 50 ms pass.
    fn wait(&self, seen: u32) {
        match self {
            ChildWake::Events { listener, .. } => {
                let _ = listener.timed_wait(|_| {}, Duration::from_millis(50));
            }
            ChildWake::Futex(b) => b.wait_state(seen, Duration::from_millis(50)),
        }
    }

    /// A command sample is out: tell the sim.
    fn answered(&self) -> Result<()> {
        match self {
            ChildWake::Events { notifier, .. } => {
                notifier.notify().map_err(err("notify command"))?;
            }
            ChildWake::Futex(b) => {
                b.answered();
            }
        }
        Ok(())
    }
}

/// `ticks` ticks of N robots, G per process, paced at `rate_hz` with the
/// deadline at one period, woken by `wakeup`.
pub fn run(n: usize, g: usize, rate_hz: f64, ticks: u64, exe: &Path, wakeup: Wakeup) -> Result<Measured> {
    let procs = n.div_ceil(g);
    let prefix = unique_prefix();
    let config = transport::config(&prefix)?;
    let node = transport::node(&config, "bare-sim")?;
    let limits = Limits {
        processes: procs,
        robots: n,
    };
    let services = Services::open_or_create(&node, limits, true)?;
    let state_pub = services.state_publisher(n)?;
    let cmd_sub = services
        .commands
        .subscriber_builder()
        .create()
        .map_err(err("command subscriber"))?;
    let wake = match wakeup {
        Wakeup::Events => SimWake::Events {
            notifier: Services::notifier(&services.state_ready)?,
            listener: Services::listener(&services.commands_ready)?,
            waiter: FileDescriptorSet::new(),
        },
        Wakeup::Futex => SimWake::Futex(Doorbell::create(&prefix)?),
    };
    let mut children = Vec::new();
    for p in 0..procs {
        let cfg = ChildConfig {
            prefix: prefix.clone(),
            first: (p * g) as u32,
            count: g.min(n - p * g) as u32,
            processes: procs,
            robots: n,
            wakeup,
        };
        children.push(
            std::process::Command::new(exe)
                .arg("--bare-child")
                .arg(serde_json::to_string(&cfg)?)
                .stdin(Stdio::null())
                .process_group(0)
                .spawn()
                .context("start a bare child")?,
        );
    }
    let result = wait_for_hellos(&cmd_sub, &wake, n).and_then(|()| {
        let _ = state_pub.update_connections();
        measure(&state_pub, &cmd_sub, &wake, n, procs, rate_hz, ticks)
    });
    // stop the children, then remove what the run left
    if let Ok(s) = state_pub.loan_slice_uninit(0) {
        let mut s = s;
        *s.user_header_mut() = StateHeader {
            flags: STATE_STOP,
            ..StateHeader::default()
        };
        let s = s.write_from_fn(|_| unreachable_sample());
        let _ = s.send();
        let _ = wake.ring();
    }
    let until = Instant::now() + Duration::from_secs(2);
    for c in &mut children {
        while c.try_wait().ok().flatten().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = c.kill();
        let _ = c.wait();
    }
    transport::remove_dead_nodes(&config);
    drop((state_pub, cmd_sub, wake, services, node));
    transport::remove_run_files(&prefix);
    result
}

/// The state the bare transports send: N robots in a row, at rest.
pub fn fixed_robots(n: usize) -> Vec<RobotSample> {
    (0..n as u32)
        .map(|id| RobotSample {
            position: [id as f64, 0.0, 0.0],
            velocity: [0.0; 3],
            fiedler: 0.0,
            id,
            status: 0,
            estimator: Default::default(),
        })
        .collect()
}

/// A harness child's exit: 0, or 1 with its error on stderr.
pub fn exit(what: &str, r: Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("latency-bench {what}: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// `latency-bench --bare-child JSON`: answers every state sample with a
/// zero command per robot served.
pub fn child(json: &str) -> ExitCode {
    exit("bare child", child_loop(json))
}

fn child_loop(json: &str) -> Result<()> {
    robot_process::transport::quiet_logs();
    let cfg: ChildConfig = serde_json::from_str(json)?;
    let parent = std::os::unix::process::parent_id();
    let config = transport::config(&cfg.prefix)?;
    let node = transport::node(&config, &format!("bare-{}", cfg.first))?;
    let services = Services::open_or_create(
        &node,
        Limits {
            processes: cfg.processes,
            robots: cfg.robots,
        },
        false,
    )?;
    let state_sub = services
        .state
        .subscriber_builder()
        .create()
        .map_err(err("state subscriber"))?;
    // the records gyroswarm's commands travel as without a trace or the
    // estimator: the core alone
    let stride = shared_types::RECORD_CORE;
    let cmd_pub = services.command_publisher(cfg.count as usize, stride)?;
    let wake = match cfg.wakeup {
        Wakeup::Events => ChildWake::Events {
            listener: Services::listener(&services.state_ready)?,
            notifier: Services::notifier(&services.commands_ready)?,
        },
        Wakeup::Futex => ChildWake::Futex(Doorbell::open(&cfg.prefix)?),
    };
    let zero = Command::zero();
    let send = |f: &dyn Fn(u32) -> CommandSample, sent_ns: u64, what: &'static str| -> Result<()> {
        let (s, ()) = fill_loan(&cmd_pub, cfg.count as usize, stride, |fill| {
            for j in 0..cfg.count {
                fill.push(f(cfg.first + j));
            }
            fill.seal(sent_ns, None);
        })?;
        assert!(s.is_some(), "a command for each robot");
        if let Some(s) = s {
            s.send().map_err(err(what))?;
        }
        Ok(())
    };
    send(
        &|id| {
            let mut c = robot_process::controller::codec::to_sample(id, 0, &zero, 0, 0, 0);
            c.flags = CMD_HELLO;
            c
        },
        0,
        "send hello",
    )?;
    wake.answered()?;
    let mut last_rx = Instant::now();
    loop {
        let seen = wake.seen();
        let mut latest = None;
        while let Some(s) = state_sub.receive().map_err(err("receive"))? {
            latest = Some(s);
        }
        let Some(sample) = latest else {
            if last_rx.elapsed() > Duration::from_secs(1) && std::os::unix::process::parent_id() != parent {
                return Ok(());
            }
            wake.wait(seen);
            continue;
        };
        last_rx = Instant::now();
        let rx_ns = transport::monotonic_ns();
        let h = *sample.user_header();
        drop(sample);
        if h.flags & STATE_STOP != 0 {
            return Ok(());
        }
        let sent_ns = transport::monotonic_ns();
        let delivery_ns = rx_ns.saturating_sub(h.write_ns);
        send(
            &|id| robot_process::controller::codec::to_sample(id, h.seq, &zero, 0, delivery_ns, h.tick),
            sent_ns,
            "send command",
        )?;
        wake.answered()?;
    }
}

/// A command sample's records (none when its stride is not a record's
/// length).
fn records<'a>(h: &CommandHeader, words: &'a [u64]) -> impl Iterator<Item = &'a [u8]> {
    let stride = h.stride as usize;
    let ok = shared_types::RECORD_LENGTHS.contains(&stride);
    let bytes: &[u8] = if ok { bytemuck::cast_slice(words) } else { &[] };
    bytes.chunks_exact(stride.max(8))
}

/// Waits until every robot has said hello (at most 30 s).
fn wait_for_hellos(cmd_sub: &transport::CommandSubscriber, wake: &SimWake, n: usize) -> Result<()> {
    let mut seen = vec![false; n];
    let mut left = n;
    let started = Instant::now();
    while left > 0 {
        if started.elapsed() > Duration::from_secs(30) {
            return Err(anyhow!("bare children did not connect within 30 s"));
        }
        let count = wake.seen();
        while let Some(s) = cmd_sub.receive().map_err(err("receive hello"))? {
            let h = *s.user_header();
            for r in records(&h, s.payload()) {
                let c = from_record(r, h.sent_ns);
                let i = c.robot as usize;
                if c.flags & CMD_HELLO != 0 && i < n && !seen[i] {
                    seen[i] = true;
                    left -= 1;
                }
            }
        }
        wake.wait(count, Instant::now() + Duration::from_millis(5));
    }
    Ok(())
}

/// `ticks` paced ticks: publish a state, wake the children, take the first
/// on-time answer of each robot until all answered or the deadline (one
/// period) passed.
fn measure(
    state_pub: &transport::StatePublisher,
    cmd_sub: &transport::CommandSubscriber,
    wake: &SimWake,
    n: usize,
    procs: usize,
    rate_hz: f64,
    ticks: u64,
) -> Result<Measured> {
    let robots = fixed_robots(n);
    let mut seen = vec![false; n];
    let mut pacer = Pacer::new(rate_hz);
    let period = pacer.period_ns();
    let mut m = Measured::new();
    for k in 0..ticks {
        pacer.pace();
        let seq = k + 1;
        wake.expect(procs);
        let mut s = state_pub.loan_slice_uninit(n).map_err(err("loan state"))?;
        let write_ns = transport::monotonic_ns();
        *s.user_header_mut() = StateHeader {
            seq,
            tick: k,
            write_ns,
            robots: n as u32,
            ..StateHeader::default()
        };
        let s = s.write_from_slice(&robots);
        let written = transport::monotonic_ns().saturating_sub(write_ns);
        let _ = m.write.record(written.max(1));
        s.send().map_err(err("send state"))?;
        let deadline = Instant::now() + Duration::from_nanos(period);
        let deadline_ns = transport::monotonic_ns() + period;
        wake.ring()?;
        seen.fill(false);
        let mut got = 0;
        let mut first = u64::MAX;
        let mut last_in = write_ns;
        loop {
            let count = wake.seen();
            while let Some(s) = cmd_sub.receive().map_err(err("receive"))? {
                let h = *s.user_header();
                for r in records(&h, s.payload()) {
                    let c = from_record(r, h.sent_ns);
                    let i = c.robot as usize;
                    // on time: sent within the deadline (as the sim counts)
                    if c.seq == seq && i < n && !seen[i] && c.sent_ns <= deadline_ns {
                        seen[i] = true;
                        got += 1;
                        let _ = m.delivery.record(c.delivery_ns.max(1));
                        let handoff = c.delivery_ns.saturating_sub(written).max(1);
                        let _ = m.handoff.record(handoff);
                        first = first.min(handoff);
                        last_in = transport::monotonic_ns();
                    }
                }
            }
            if got == n || Instant::now() >= deadline {
                break;
            }
            wake.wait(count, deadline);
        }
        if first != u64::MAX {
            let _ = m.handoff_first.record(first);
        }
        let end = if got < n { transport::monotonic_ns() } else { last_in };
        m.record(end.saturating_sub(write_ns), period, (n - got) as u64);
    }
    m.skipped = pacer.skipped;
    Ok(m)
}
