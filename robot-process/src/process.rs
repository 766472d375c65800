//! The robot-controller process: reads the state from shared memory, runs
//! the law for the robots it serves, returns their commands. The law itself
//! stays pure ([`gyroswarm_law::control::control`]); this is the I/O around it.

use crate::controller::group::fill_loan;
use crate::serving::{hello, Handled, Served};
pub use crate::serving::{End, RobotConfig, RuntimeError};
use crate::transport::auth::Key;
use crate::transport::Ipc;
use crate::transport::{self, err, Doorbell, Limits, Services, TransportError};
use iceoryx2::prelude::{Node, PortFactory};
use shared_types::Obstacle;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Serves robots `first .. first + count` until the sim stops the run, the
/// sim disappears, or `stop` is set; commands are signed with `key`.
pub fn run(cfg: &RobotConfig, key: &Key, stop: &AtomicBool) -> Result<End, RuntimeError> {
    run_with(cfg, key, stop, &mut |_| {})
}

/// The robot process's iceoryx2 ports (the node last: dropped after them).
struct Ports {
    state_sub: transport::StateSubscriber,
    obstacle_sub: transport::ObstacleSubscriber,
    index_sub: transport::IndexSubscriber,
    cmd_pub: transport::CommandPublisher,
    bell: Doorbell,
    services: Services,
    _node: Node<Ipc>,
}

impl Ports {
    /// Opens the run's services and this process's ports.
    fn open(cfg: &RobotConfig, stride: usize) -> Result<Self, RuntimeError> {
        let config = transport::config(&cfg.prefix)?;
        let node = transport::node(&config, &format!("robot-{}", cfg.first))?;
        let limits = Limits {
            processes: cfg.processes,
            robots: cfg.robots,
        };
        let services = Services::open_or_create(&node, limits, false)?;
        Ok(Ports {
            state_sub: services
                .state
                .subscriber_builder()
                .create()
                .map_err(err("state subscriber"))?,
            obstacle_sub: services
                .obstacles
                .subscriber_builder()
                .create()
                .map_err(err("obstacle subscriber"))?,
            index_sub: services
                .index
                .subscriber_builder()
                .create()
                .map_err(err("index subscriber"))?,
            cmd_pub: services.command_publisher(cfg.count as usize, stride)?,
            bell: Doorbell::open(&cfg.prefix)?,
            services,
            _node: node,
        })
    }

    /// Sends a loaned command sample and rings the sim's doorbell (which
    /// wakes the sim if this was the last answer it waits for); `what`
    /// names the send in an error.
    fn send(&self, s: transport::CommandLoan, what: &'static str) -> Result<(), TransportError> {
        s.send().map_err(err(what))?;
        self.bell.answered();
        Ok(())
    }

    /// Says hello for every robot served, signed: the sim then knows the
    /// process is ready (or a restarted one has rejoined).
    fn hello(&self, cfg: &RobotConfig, key: &Key, stride: usize) -> Result<(), TransportError> {
        let (loan, ()) = fill_loan(&self.cmd_pub, cfg.count as usize, stride, |fill| hello(cfg, key, fill))?;
        assert!(loan.is_some(), "a hello for each robot served");
        match loan {
            Some(loan) => self.send(loan, "send hello"),
            None => Ok(()),
        }
    }

    /// The obstacle table, from the service's history (the sim keeps
    /// updating its connections until every robot has said hello); or why
    /// the process should end instead.
    fn obstacles(&self, stop: &AtomicBool, parent: u32) -> Result<Result<Vec<Obstacle>, End>, RuntimeError> {
        let wait = Duration::from_secs(20);
        let started = Instant::now();
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Err(End::Interrupted));
            }
            if let Some(s) = self.obstacle_sub.receive().map_err(err("receive obstacles"))? {
                return Ok(Ok(s.payload().to_vec()));
            }
            if std::os::unix::process::parent_id() != parent {
                return Ok(Err(End::SimGone));
            }
            if started.elapsed() > wait {
                return Err(RuntimeError::NoObstacles(wait));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Whether the sim is gone: this process was reparented, or the state
    /// service has no publisher.
    fn sim_gone(&self, parent: u32) -> bool {
        std::os::unix::process::parent_id() != parent
            || self.services.state.dynamic_config().number_of_publishers() == 0
    }
}

/// [`run`], calling `after_tick(ticks served so far)` after each answered
/// state sample (the binary uses it to count allocations in steady state).
pub fn run_with(
    cfg: &RobotConfig,
    key: &Key,
    stop: &AtomicBool,
    after_tick: &mut dyn FnMut(u64),
) -> Result<End, RuntimeError> {
    match &cfg.zenoh {
        Some(endpoint) => crate::remote::run(cfg, endpoint, key, stop, after_tick),
        None => run_shm(cfg, key, stop, after_tick),
    }
}

/// The loop over iceoryx2 shared memory.
fn run_shm(
    cfg: &RobotConfig,
    key: &Key,
    stop: &AtomicBool,
    after_tick: &mut dyn FnMut(u64),
) -> Result<End, RuntimeError> {
    let parent = std::os::unix::process::parent_id();
    let stride = cfg.group().stride();
    let ports = Ports::open(cfg, stride)?;
    // a robot says hello only once it has the obstacle table, so tick 0
    // finds it ready
    let obstacles = match ports.obstacles(stop, parent)? {
        Ok(o) => o,
        Err(end) => return Ok(end),
    };
    // ready before the hello: building the controllers (the obstacle
    // grid, the lists' room) took a 1 024-robot process past tick 0's
    // deadline when it came after
    let mut served = Served::new(cfg, obstacles, key);
    ports.hello(cfg, key, stride)?;
    let mut last_rx_ns = transport::monotonic_ns();
    // the doorbell's count read before the last look for samples, which
    // left none queued, when no sleep came after it: while the count is
    // still that, no state was published since (the sim rings after
    // each), so the look after an answer is not made again. After a
    // sleep it always is: the doorbell stays a hint (docs/model.md)
    let mut drained = None;
    // waits since the last sample: the first after an answer reads no
    // clock for the check that the sim is gone
    let mut idle = 0u32;
    let mut ticks = 0u64;

    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(End::Interrupted);
        }
        // the count before the samples (see Doorbell)
        let seen = ports.bell.states();
        let mut latest = None;
        if drained != Some(seen) {
            while let Some(s) = ports.state_sub.receive().map_err(err("receive state"))? {
                latest = Some(s);
            }
            drained = Some(seen);
        }
        let Some(sample) = latest else {
            if idle > 0
                && transport::monotonic_ns().saturating_sub(last_rx_ns) > 1_000_000_000
                && ports.sim_gone(parent)
            {
                return Ok(End::SimGone);
            }
            idle = idle.saturating_add(1);
            drained = None;
            // A signal interrupts the wait; the loop then sees `stop`.
            ports.bell.wait_state(seen, Duration::from_millis(50));
            continue;
        };
        let rx_ns = transport::monotonic_ns();
        last_rx_ns = rx_ns;
        idle = 0;
        let h = *sample.user_header();
        let robots = sample.payload();
        // the sim's neighbourhood index of this very sample, if it sent one
        // (it sends it before the state; for a swarm of at most
        // SMALL_SWARM robots it has no index publisher, and the robots
        // scan the whole swarm: no receive is tried)
        let fresh = served.fresh(&h);
        let mut index = None;
        if robots.len() > gyroswarm_law::grid::SMALL_SWARM && fresh {
            while let Some(s) = ports.index_sub.receive().map_err(err("receive index"))? {
                if s.user_header().seq == h.seq && s.user_header().robots as usize == robots.len() {
                    index = Some(s);
                }
            }
        }
        let view = index
            .as_ref()
            .and_then(|s| gyroswarm_law::grid::GridView::from_index(s.user_header(), s.payload()));
        if !fresh {
            // the stop, or a state seen before: nothing is answered, so
            // nothing is loaned (an empty Vec: no allocation)
            match served.on_state(&h, robots, view.as_ref(), rx_ns, &mut Vec::new())? {
                Handled::Stop => return Ok(End::Stopped),
                // (a state not fresh is never answered)
                Handled::Skip | Handled::Answered => continue,
            }
        }
        // the commands are written where they are sent from: the sample
        // is loaned first (dropped unsent if the state is not answered)
        let (loan, handled) = fill_loan(&ports.cmd_pub, cfg.count as usize, stride, |fill| {
            served.on_state(&h, robots, view.as_ref(), rx_ns, fill)
        })?;
        let handled = handled?;
        drop(index);
        drop(sample);
        match handled {
            Handled::Stop => return Ok(End::Stopped),
            Handled::Skip => continue,
            Handled::Answered => {}
        }
        // a group answers for every robot it serves: every word written
        assert!(loan.is_some(), "a command for each robot served");
        if let Some(loan) = loan {
            ports.send(loan, "send command")?;
        }
        ticks += 1;
        after_tick(ticks);
    }
}

/// Moves this process, started by a launcher in a process group of its
/// own, into a session of its own (and a new process group, which it
/// leads). Linux's autogroup (`kernel.sched_autogroup_enabled`, on by
/// default where built in) schedules each session's processes as one
/// group: in the sim's session the sim and every robot process would be
/// one entity beside each other runnable task (kernel threads among
/// them); in sessions of their own each robot process is one (in the root
/// cpu cgroup: autogroup does not apply in another). On the 2-vCPU hosts
/// the missed ratio was lower so in most interleaved pairs; why, the
/// traces do not settle (docs/performance.md, "Sessions of their own").
/// A session has no controlling terminal: a terminal's Ctrl-C still
/// reaches the sim only.
///
/// `setsid` refuses a process group's leader, which the launcher made this
/// process: it first joins its parent's group, then leaves it with its
/// session. Between its `setpgid` and its `setsid`, a terminal's signal to
/// that group (the sim's, in the foreground) would reach it too, before its
/// handlers are installed, and end it. Where a step is refused (the parent
/// already gone) it stays in a group of its own, as it was started.
///
/// In the sim's session, a robot process stopped by `--stall-robot` was
/// continued by the kernel when the sim died (an orphaned process group
/// gets SIGHUP and SIGCONT); in a session of its own it is not, so it also
/// asks for SIGCONT when its parent dies (`PR_SET_PDEATHSIG`), and then
/// finds the sim gone as any robot process does. To a running process
/// SIGCONT does nothing.
pub fn own_session() -> rustix::io::Result<()> {
    use rustix::process::{getpgid, getppid, getsid, set_parent_process_death_signal, setpgid, setsid, Signal};
    set_parent_process_death_signal(Some(Signal::CONT))?;
    if getsid(None)? == rustix::process::getpid() {
        return Ok(());
    }
    let parent = getppid().ok_or(rustix::io::Errno::SRCH)?;
    setpgid(None, Some(getpgid(Some(parent))?))?;
    setsid().map(drop).or_else(|e| {
        // back to a group of its own
        setpgid(None, None)?;
        Err(e)
    })
}

/// The whole robot process behind `NAME --config JSON` with the key on
/// stdin: parses, protects the process, installs the signal handler, runs,
/// and maps the end to an exit code (0 stopped or interrupted, 1 the sim is
/// gone or a failure, 2 bad input). Returns the configuration it ran, if
/// any. `robot-process` is this and an allocation counter; the latency
/// harness runs it too, so both run the same controller.
pub fn process_main(
    name: &str,
    args: &[String],
    after_tick: &mut dyn FnMut(u64),
) -> (std::process::ExitCode, Option<RobotConfig>) {
    use std::process::ExitCode;
    if args
        .iter()
        .skip(1)
        .any(|a| a.starts_with("--zenoh-connect") || a.starts_with("--key-file") || a == "--help")
    {
        return crate::remote::remote_main(name, args, after_tick);
    }
    let json = match args {
        [_, flag, json] if flag == "--config" => json,
        _ => {
            eprintln!(
                "{name}: usage: {name} --config JSON (started by `sim-process run --controllers ipc`), \
                 or {name} --zenoh-connect tcp/HOST:PORT --key-file FILE (on another host: docs/zenoh.md)"
            );
            return (ExitCode::from(2), None);
        }
    };
    let cfg: RobotConfig = match serde_json::from_str(json) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{name}: error: --config: {e}");
            return (ExitCode::from(2), None);
        }
    };
    // started by the launcher (its stdin a pipe, not a terminal a user
    // typed the command in); a refusal leaves it as the launcher started
    // it: nothing to report
    if !std::io::IsTerminal::is_terminal(&std::io::stdin()) {
        let _ = own_session();
    }
    if let Err(e) = crate::transport::auth::protect_process() {
        eprintln!("{name}: error: cannot make the process non-dumpable: {e}");
        return (ExitCode::from(1), None);
    }
    // only now may the launcher send the key (see sim_process::sources::ipc::launcher)
    {
        use std::io::Write;
        let mut out = std::io::stdout();
        if writeln!(out, "ready").and_then(|_| out.flush()).is_err() {
            eprintln!("{name}: error: cannot tell the launcher it is ready");
            return (ExitCode::from(1), None);
        }
    }
    let mut line = String::new();
    let key = match std::io::stdin()
        .read_line(&mut line)
        .map_err(|e| e.to_string())
        .and_then(|_| Key::from_hex(&line).map_err(|e| e.to_string()))
    {
        Ok(k) => k,
        Err(e) => {
            eprintln!("{name}: error: no command key on stdin ({e}); robot processes are started by sim-process");
            return (ExitCode::from(2), None);
        }
    };
    line.clear();
    transport::quiet_logs();
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let flag = std::sync::Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("{name}: error: cannot install the signal handler: {e}");
        return (ExitCode::from(1), None);
    }
    let ids = format!("{}..{}", cfg.first, cfg.first + cfg.count);
    let code = crate::serving::exit_code(name, &ids, run_with(&cfg, &key, &stop, after_tick));
    (code, Some(cfg))
}
