//! Where a run's large inputs come from, read from its recording
//! (docs/recording.md): each robot-tick whose ‖u‖ passes a threshold, with
//! the law's terms then and what became of the robot in the ticks before
//! (did it miss, and did the rest of its process miss with it).
//!
//! ```sh
//! sim=target/release/sim-process
//! $sim run scenarios/swarm-1024-connected.toml --seed 2 --record runs/s2.mcap --out runs/s2
//! cargo run --release --example large_inputs -- runs/s2.mcap --above 50 --robots-per-process 64
//! ```
//!
//! Prints one line per episode (a robot's run of ticks above the
//! threshold, at its largest ‖u‖): its terms, the robot's status in the
//! 20 ticks before (`.` free, `a` avoiding, `b` braking, `M` missed, `L`
//! lost), how many of its process's robots missed in each of them, and the
//! distribution of miss streaks over the whole run.
//!
//! It reads the whole file into memory: a recording of 100 s of 1024
//! robots at 100 Hz is about 2 GB and takes about 45 s.

use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor, ReflectMessage, Value};
use std::collections::{BTreeMap, VecDeque};

const HISTORY: usize = 20;

fn field<'a>(m: &'a DynamicMessage, name: &str) -> std::borrow::Cow<'a, Value> {
    m.get_field_by_name(name)
        .unwrap_or_else(|| panic!("{} has no field {name}", m.descriptor().full_name()))
}

fn norm(m: &DynamicMessage, name: &str) -> f64 {
    let v = field(m, name);
    let v = v.as_message().expect("a Vec3");
    let c = |n: &str| field(v, n).as_f64().expect("a double");
    (c("x").powi(2) + c("y").powi(2) + c("z").powi(2)).sqrt()
}

#[derive(Clone, Copy)]
struct Row {
    u: f64,
    ud: f64,
    ua: f64,
    b: f64,
    speed: f64,
    status: u8,
}

struct Episode {
    robot: usize,
    tick: u64,
    at: Row,
    before: String,
    process_missed: Vec<usize>,
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .ok_or_else(|| anyhow::anyhow!("usage: large_inputs FILE.mcap [--above N] [--robots-per-process P]"))?;
    let opt = |name: &str, default: f64| -> anyhow::Result<f64> {
        match args.iter().position(|a| a == name) {
            Some(i) => Ok(args
                .get(i + 1)
                .ok_or_else(|| anyhow::anyhow!("{name} needs a value"))?
                .parse()?),
            None => Ok(default),
        }
    };
    let above = opt("--above", 50.0)?;
    let per_process = opt("--robots-per-process", 64.0)? as usize;
    let bytes = std::fs::read(path)?;

    let mut descs: BTreeMap<u16, MessageDescriptor> = BTreeMap::new();
    let mut history: Vec<VecDeque<Row>> = Vec::new();
    let mut process_history: VecDeque<Vec<usize>> = VecDeque::new();
    let mut open: Vec<Option<Episode>> = Vec::new();
    let mut episodes: Vec<Episode> = Vec::new();
    // streak length of consecutive missed ticks -> how many streaks
    let mut streaks: BTreeMap<u32, u64> = BTreeMap::new();
    let mut streak: Vec<u32> = Vec::new();
    let mut ticks = 0u64;
    let mut whole_process_misses = 0u64;
    let mut missed_robot_ticks = 0u64;

    for m in mcap::MessageStream::new(&bytes)? {
        let m = m?;
        if m.channel.topic != "/robots" {
            continue;
        }
        let desc = match descs.get(&m.channel.id) {
            Some(d) => d.clone(),
            None => {
                let schema = m.channel.schema.as_ref().expect("a schema");
                let pool = DescriptorPool::decode(&*schema.data)?;
                let d = pool.get_message_by_name(&schema.name).expect("the schema's message");
                descs.insert(m.channel.id, d.clone());
                d
            }
        };
        let msg = DynamicMessage::decode(desc, &*m.data)?;
        let tick = field(&msg, "tick").as_u64().expect("tick");
        let robots = field(&msg, "robots");
        let robots = robots.as_list().expect("repeated robots");
        if history.is_empty() {
            history = vec![VecDeque::with_capacity(HISTORY + 1); robots.len()];
            open = (0..robots.len()).map(|_| None).collect();
            streak = vec![0; robots.len()];
        }
        ticks += 1;
        let mut missed_by_process = vec![0usize; robots.len().div_ceil(per_process)];
        let mut rows = Vec::with_capacity(robots.len());
        for r in robots {
            let r = r.as_message().expect("a Robot");
            let status = field(r, "status").as_enum_number().expect("status") as u8;
            rows.push(Row {
                u: norm(r, "u"),
                ud: norm(r, "ud"),
                ua: norm(r, "ua"),
                b: norm(r, "b"),
                speed: norm(r, "velocity"),
                status,
            });
        }
        for (i, row) in rows.iter().enumerate() {
            if row.status == 3 {
                missed_by_process[i / per_process] += 1;
                missed_robot_ticks += 1;
                streak[i] += 1;
            } else if streak[i] > 0 {
                *streaks.entry(streak[i]).or_default() += 1;
                streak[i] = 0;
            }
        }
        whole_process_misses += missed_by_process.iter().filter(|&&n| n == per_process).count() as u64;
        for (i, row) in rows.iter().enumerate() {
            if row.u > above {
                let better = open[i].as_ref().is_none_or(|e| row.u > e.at.u);
                if better {
                    let before: String = history[i]
                        .iter()
                        .map(|r| ['.', 'a', 'b', 'M', 'L'][r.status.min(4) as usize])
                        .collect();
                    let process_missed = process_history.iter().map(|p| p[i / per_process]).collect();
                    open[i] = Some(Episode {
                        robot: i,
                        tick,
                        at: *row,
                        before,
                        process_missed,
                    });
                }
            } else if let Some(e) = open[i].take() {
                episodes.push(e);
            }
            let h = &mut history[i];
            if h.len() == HISTORY {
                h.pop_front();
            }
            h.push_back(*row);
        }
        if process_history.len() == HISTORY {
            process_history.pop_front();
        }
        process_history.push_back(missed_by_process);
    }
    // streaks still running when the recording ends
    for &n in streak.iter().filter(|&&n| n > 0) {
        *streaks.entry(n).or_default() += 1;
    }
    episodes.extend(open.into_iter().flatten());
    episodes.sort_by_key(|e| e.tick);

    println!("{ticks} ticks; {} episodes with ‖u‖ > {above} N", episodes.len());
    println!(
        "missed robot-ticks {missed_robot_ticks}; whole-process misses (all {per_process} robots of a process in one tick) {whole_process_misses}"
    );
    println!("miss streaks (ticks in a row: count): {streaks:?}");
    println!("tick robot ‖u‖ ‖ud‖ ‖σua‖ ‖σb‖ speed | status in the {HISTORY} ticks before | its process's missed robots then");
    for e in &episodes {
        let p: Vec<String> = e.process_missed.iter().map(|n| n.to_string()).collect();
        println!(
            "{} {} {:.1} {:.2} {:.2} {:.1} {:.3} | {} | {}",
            e.tick,
            e.robot,
            e.at.u,
            e.at.ud,
            e.at.ua,
            e.at.b,
            e.at.speed,
            e.before,
            p.join(",")
        );
    }
    Ok(())
}
