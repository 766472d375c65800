//! The machine's floor for one wake-up: two processes waking each other in
//! turn, no data, no law — through iceoryx2's datagram events (the
//! `state-ready` and `commands-ready` services `bare` uses) or through the
//! loop's doorbell (a shared futex each way, as `gyroswarm` and
//! `bare-futex` wake). Half a ping-pong's round trip is the one-way wake-up
//! a tick pays at least once per robot process it wakes, and once more for
//! each time the sim is woken.

use crate::bare::Wakeup;
use anyhow::{anyhow, Context, Result};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2_bb_posix::file_descriptor_set::FileEvent;
use robot_process::transport::{self, err, Doorbell, FileDescriptorSet, Ipc, Limits, Services};
use serde::Serialize;
use sim_process::sources::ipc::unique_prefix;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{ExitCode, Stdio};
use std::time::{Duration, Instant};

/// `machine.json`'s `wake_up`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct WakeUp {
    /// Ping-pongs measured.
    pub samples: u64,
    /// Half the ping-pong round trip, µs.
    pub one_way_p50_us: f64,
    /// See `one_way_p50_us`.
    pub one_way_p99_us: f64,
    /// The round trip itself, µs.
    pub round_trip_p50_us: f64,
}

/// Waits as the loop waits (`transport::wait_until`: select(2) on the
/// listener's socket, an hrtimer timeout) until a wake-up or `timeout`;
/// whether one came.
fn woken(listener: &Listener<Ipc>, waiter: &FileDescriptorSet, timeout: Duration) -> bool {
    if listener.try_wait(|_| {}).is_ok_and(|n| n > 0) {
        return true;
    }
    if let Ok(guard) = waiter.add(listener) {
        let _ = waiter.timed_wait(timeout, FileEvent::Read, |_| {});
        drop(guard);
    }
    listener.try_wait(|_| {}).is_ok_and(|n| n > 0)
}

/// Ping-pongs for `seconds` with a child started from `exe`, woken by
/// `wakeup`.
pub fn run(exe: &Path, seconds: f64, wakeup: Wakeup) -> Result<WakeUp> {
    let prefix = unique_prefix();
    let config = transport::config(&prefix)?;
    let node = transport::node(&config, "pingpong-sim")?;
    let services = Services::open_or_create(
        &node,
        Limits {
            processes: 1,
            robots: 1,
        },
        true,
    )?;
    let result = (|| {
        let bell = match wakeup {
            Wakeup::Events => None,
            Wakeup::Futex => Some(Doorbell::create(&prefix)?),
        };
        let ping = Services::notifier(&services.state_ready)?;
        let pong = Services::listener(&services.commands_ready)?;
        let mut child = std::process::Command::new(exe)
            .arg("--pingpong-child")
            .arg(&prefix)
            .arg(serde_json::to_string(&wakeup)?)
            .stdin(Stdio::null())
            .process_group(0)
            .spawn()
            .context("start the ping-pong child")?;
        let waiter = FileDescriptorSet::new();
        let r = match &bell {
            None => measure(
                &mut child,
                seconds,
                || Ok(ping.notify().map(|_| ()).map_err(err("ping"))?),
                |t| woken(&pong, &waiter, t),
            ),
            Some(b) => {
                let mut answers = 0;
                measure(
                    &mut child,
                    seconds,
                    || {
                        b.expect(1);
                        b.ring_state();
                        Ok(())
                    },
                    |t| {
                        // the pong: the answers' count moved
                        let until = Instant::now() + t;
                        loop {
                            let now = b.answers();
                            if now != answers {
                                answers = now;
                                return true;
                            }
                            if Instant::now() >= until {
                                return false;
                            }
                            b.wait_answers(now, until);
                        }
                    },
                )
            }
        };
        let _ = child.kill();
        let _ = child.wait();
        r
    })();
    transport::remove_dead_nodes(&config);
    drop((services, node));
    transport::remove_run_files(&prefix);
    result
}

/// The ping-pongs: `ping()` wakes the child, `pong(t)` waits up to `t` for
/// its answer (whether it came).
fn measure(
    child: &mut std::process::Child,
    seconds: f64,
    mut ping: impl FnMut() -> Result<()>,
    mut pong: impl FnMut(Duration) -> bool,
) -> Result<WakeUp> {
    // the child's hello: it answers once its ports exist
    if !pong(Duration::from_secs(30)) {
        return Err(anyhow!("the ping-pong child did not start within 30 s"));
    }
    let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)?;
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < until {
        let t0 = transport::monotonic_ns();
        ping()?;
        // a loaded machine can hold a runnable child off the CPU for a
        // second (seen while a test suite and a build shared 2 cores):
        // that is a slow sample, not a dead child, while it lives
        let mut answered = pong(Duration::from_secs(1));
        let give_up = Instant::now() + Duration::from_secs(10);
        while !answered && Instant::now() < give_up && child.try_wait().is_ok_and(|s| s.is_none()) {
            answered = pong(Duration::from_secs(1));
        }
        if !answered {
            return Err(anyhow!("the ping-pong child stopped answering"));
        }
        let _ = h.record(transport::monotonic_ns().saturating_sub(t0).max(1));
    }
    Ok(WakeUp {
        samples: h.len(),
        one_way_p50_us: h.value_at_quantile(0.5) as f64 / 2e3,
        one_way_p99_us: h.value_at_quantile(0.99) as f64 / 2e3,
        round_trip_p50_us: h.value_at_quantile(0.5) as f64 / 1e3,
    })
}

/// `latency-bench --pingpong-child PREFIX WAKEUP`: answers every ping with
/// a pong until killed (or, its parent gone, on its own).
pub fn child(prefix: &str, wakeup: &str) -> ExitCode {
    crate::bare::exit("ping-pong child", child_loop(prefix, wakeup))
}

fn child_loop(prefix: &str, wakeup: &str) -> Result<()> {
    transport::quiet_logs();
    let wakeup: Wakeup = serde_json::from_str(wakeup)?;
    let parent = std::os::unix::process::parent_id();
    let config = transport::config(prefix)?;
    let node = transport::node(&config, "pingpong-robot")?;
    let services = Services::open_or_create(
        &node,
        Limits {
            processes: 1,
            robots: 1,
        },
        false,
    )?;
    let gone = || std::os::unix::process::parent_id() != parent;
    match wakeup {
        Wakeup::Events => {
            let ping = Services::listener(&services.state_ready)?;
            let pong = Services::notifier(&services.commands_ready)?;
            let waiter = FileDescriptorSet::new();
            pong.notify().map_err(err("hello"))?;
            loop {
                if woken(&ping, &waiter, Duration::from_millis(200)) {
                    pong.notify().map_err(err("pong"))?;
                } else if gone() {
                    return Ok(());
                }
            }
        }
        Wakeup::Futex => {
            let bell = Doorbell::open(prefix)?;
            let mut last = bell.states();
            bell.answered();
            loop {
                let now = bell.states();
                if now != last {
                    last = now;
                    bell.answered();
                } else if gone() {
                    return Ok(());
                } else {
                    bell.wait_state(now, Duration::from_millis(200));
                }
            }
        }
    }
}
