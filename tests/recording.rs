//! Recordings (`--record`), the live view (`--live`) and `world.json`
//! replays (docs/recording.md), end to end through the `sim-process`
//! binary: files read back with the `mcap` crate, every message decoded
//! with the schema the file carries, a WebSocket client speaking Foxglove's
//! protocol, real signals.

mod common;

use common::*;
use foxglove::Decode;
use prost_reflect::{DescriptorPool, DynamicMessage, ReflectMessage, Value};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

const T: Duration = Duration::from_secs(120);
const TOPICS: [&str; 5] = ["/latency", "/obstacles", "/robots", "/scene", "/swarm"];

/// A started sim, killed with its process group if the test fails before
/// it ends (a long run must not outlive its test).
struct Sim(std::process::Child);

impl Drop for Sim {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            signal_group(self.0.id(), "KILL");
            let _ = self.0.wait();
        }
    }
}

fn paper_path() -> String {
    scenario_path("paper.toml").display().to_string()
}

/// Every message of a recording, by topic, each decoded with its channel's
/// schema (the test fails on a message its schema does not describe).
struct Recording {
    by_topic: BTreeMap<String, Vec<(u64, DynamicMessage, Vec<u8>)>>,
    has_summary: bool,
    compressions: Vec<String>,
}

fn decode_all(bytes: &[u8]) -> Recording {
    let mut pools: BTreeMap<u16, prost_reflect::MessageDescriptor> = BTreeMap::new();
    let mut by_topic: BTreeMap<String, Vec<(u64, DynamicMessage, Vec<u8>)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).expect("an MCAP file") {
        let m = m.expect("every record reads back");
        let ch = &m.channel;
        assert_eq!(ch.message_encoding, "protobuf", "{}", ch.topic);
        let desc = pools.entry(ch.id).or_insert_with(|| {
            let schema = ch.schema.as_ref().expect("every channel has a schema");
            assert_eq!(schema.encoding, "protobuf", "{}", ch.topic);
            let pool = DescriptorPool::decode(&*schema.data).expect("the schema is a FileDescriptorSet");
            pool.get_message_by_name(&schema.name)
                .unwrap_or_else(|| panic!("{}: schema names {} but does not define it", ch.topic, schema.name))
        });
        let msg = DynamicMessage::decode(desc.clone(), &*m.data)
            .unwrap_or_else(|e| panic!("{}: a message its schema does not decode: {e}", ch.topic));
        by_topic
            .entry(ch.topic.clone())
            .or_default()
            .push((m.log_time, msg, m.data.to_vec()));
    }
    let summary = mcap::Summary::read(bytes).expect("summary section reads");
    let compressions = summary
        .as_ref()
        .map(|s| s.chunk_indexes.iter().map(|c| c.compression.clone()).collect())
        .unwrap_or_default();
    Recording {
        by_topic,
        has_summary: summary.is_some(),
        compressions,
    }
}

fn field<'a>(m: &'a DynamicMessage, name: &str) -> std::borrow::Cow<'a, Value> {
    m.get_field_by_name(name)
        .unwrap_or_else(|| panic!("{} has no field {name}", m.descriptor().full_name()))
}

fn f64_of(m: &DynamicMessage, name: &str) -> f64 {
    field(m, name)
        .as_f64()
        .unwrap_or_else(|| panic!("{name} is not a double"))
}

fn vec3(m: &DynamicMessage, name: &str) -> [f64; 3] {
    let v = field(m, name);
    let v = v.as_message().expect("a Vec3");
    [f64_of(v, "x"), f64_of(v, "y"), f64_of(v, "z")]
}

/// `/robots` positions, robot by robot, tick by tick.
fn positions(rec: &Recording) -> Vec<Vec<[f64; 3]>> {
    rec.by_topic["/robots"]
        .iter()
        .map(|(_, m, _)| {
            let robots = field(m, "robots");
            robots
                .as_list()
                .expect("robots is repeated")
                .iter()
                .map(|r| vec3(r.as_message().expect("a Robot"), "position"))
                .collect()
        })
        .collect()
}

/// trace.csv's positions, tick by tick (rows are robot-major within a tick).
fn trace_positions(trace: &[u8], robots: usize) -> Vec<Vec<[f64; 3]>> {
    let text = std::str::from_utf8(trace).unwrap();
    let rows: Vec<[f64; 3]> = text
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            [c[2].parse().unwrap(), c[3].parse().unwrap(), c[4].parse().unwrap()]
        })
        .collect();
    rows.chunks(robots).map(|c| c.to_vec()).collect()
}

/// Asserts two runs' positions equal bit for bit (naming the first that differs).
fn assert_same_bits(a: &[Vec<[f64; 3]>], b: &[Vec<[f64; 3]>]) {
    assert_eq!(a.len(), b.len(), "ticks");
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        let bits = |p: &Vec<[f64; 3]>| p.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert!(bits(x) == bits(y), "tick {k}: {x:?} != {y:?}");
    }
}

#[test]
fn a_recording_reads_back_whole_and_its_positions_are_the_traces_bit_for_bit() {
    let d = tempfile::tempdir().unwrap();
    let file = d.path().join("one.mcap");
    let f = file.display().to_string();
    let p = paper_path();
    let trace = trace_of(
        &[
            "run",
            &p,
            "--controllers",
            "inproc",
            "--robots",
            "4",
            "--ticks",
            "600",
            "--record",
            &f,
        ],
        &d.path().join("run"),
        T,
    );
    let rec = decode_all(&std::fs::read(&file).unwrap());
    assert!(rec.has_summary, "a finished recording has its summary section");
    assert!(!rec.compressions.is_empty() && rec.compressions.iter().all(|c| c == "zstd"));
    // one scene, one robots and one swarm message per tick; the obstacles
    // once; no latency in process
    for (topic, n) in [("/scene", 600), ("/robots", 600), ("/swarm", 600), ("/obstacles", 1)] {
        assert_eq!(rec.by_topic.get(topic).map_or(0, Vec::len), n, "{topic}");
    }
    assert!(!rec.by_topic.contains_key("/latency"));
    // log times are simulated time: tick k at k·dt
    let dt = paper().dt;
    for (k, (t, m, _)) in rec.by_topic["/swarm"].iter().enumerate() {
        assert_eq!(*t, (k as f64 * dt * 1e9).round() as u64);
        assert_eq!(f64_of(m, "t"), k as f64 * dt);
        assert!(field(m, "wall_time_ns").as_u64().unwrap() > 1_600_000_000_000_000_000);
    }
    // the robots' positions are trace.csv's, bit for bit
    let recorded = positions(&rec);
    let traced = trace_positions(&trace, 4);
    assert_eq!(recorded.len(), 600);
    assert_same_bits(&recorded, &traced);
    // the scene decodes as Foxglove's own SceneUpdate: 4 spheres at the
    // robots' positions, and the 150 obstacles
    let (_, _, raw) = &rec.by_topic["/scene"][10];
    let scene = foxglove::messages::SceneUpdate::decode(&raw[..]).unwrap();
    let spheres = &scene.entities[0].spheres;
    assert_eq!(spheres.len(), 4);
    let at = spheres[2].pose.as_ref().unwrap().position.as_ref().unwrap();
    assert_eq!([at.x, at.y, at.z], recorded[10][2]);
    let (_, _, raw) = &rec.by_topic["/obstacles"][0];
    let obstacles = foxglove::messages::SceneUpdate::decode(&raw[..]).unwrap();
    assert_eq!(obstacles.entities[0].spheres.len(), 150);
    let s = summary(&d.path().join("run"));
    assert_eq!(s["recording"]["frames"], 600);
    assert_eq!(s["recording"]["dropped_frames"], 0);
}

#[test]
fn a_multiprocess_recording_has_the_latency_of_every_tick() {
    let d = tempfile::tempdir().unwrap();
    let file = d.path().join("ipc.mcap");
    let f = file.display().to_string();
    let out = d.path().join("run").display().to_string();
    let p = paper_path();
    let o = sim_process(
        &[
            "run",
            &p,
            "--robots",
            "3",
            "--ticks",
            "300",
            "--controllers",
            "ipc",
            "--clock",
            "lockstep",
            "--record",
            &f,
            "--out",
            &out,
        ],
        T,
    );
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = decode_all(&std::fs::read(&file).unwrap());
    assert_eq!(rec.by_topic.keys().map(String::as_str).collect::<Vec<_>>(), TOPICS);
    let lat = &rec.by_topic["/latency"];
    assert_eq!(lat.len(), 300);
    for (k, (_, m, _)) in lat.iter().enumerate() {
        assert_eq!(field(m, "tick").as_u64(), Some(k as u64));
        assert!(f64_of(m, "round_trip_us") > 0.0);
        assert!(f64_of(m, "state_delivery_max_us") <= f64_of(m, "round_trip_us"));
        assert_eq!(field(m, "missed").as_u32(), Some(0), "lockstep misses nothing");
    }
}

/// The port a `--live 127.0.0.1:0` run printed on stderr.
fn live_port(stderr: &Path) -> Option<u16> {
    let text = std::fs::read_to_string(stderr).ok()?;
    let rest = text.split("ws://127.0.0.1:").nth(1)?;
    rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

#[test]
fn a_websocket_client_receives_live_scene_updates() {
    use tungstenite::client::IntoClientRequest;
    use tungstenite::Message;
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("run").display().to_string();
    let p = paper_path();
    let mut sim = Sim(spawn_sim(
        &[
            "run",
            &p,
            "--robots",
            "3",
            "--ticks",
            "6000",
            "--controllers",
            "ipc",
            "--clock",
            "realtime",
            "--live",
            "127.0.0.1:0",
            "--out",
            &out,
        ],
        d.path(),
    ));
    let stderr = d.path().join("stderr.txt");
    assert!(
        wait_until(Duration::from_secs(30), || live_port(&stderr).is_some()),
        "the run says where its live view is"
    );
    let port = live_port(&stderr).unwrap();
    let mut req = format!("ws://127.0.0.1:{port}").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::connect(req).expect("the live view accepts a client");
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    // the server advertises its channels; subscribe to the scene
    let mut scene_channel = None;
    while scene_channel.is_none() {
        let Message::Text(t) = ws.read().expect("advertisements") else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
        if v["op"] == "advertise" {
            for c in v["channels"].as_array().unwrap() {
                if c["topic"] == "/scene" {
                    assert_eq!(c["schemaName"], "foxglove.SceneUpdate");
                    scene_channel = c["id"].as_u64();
                }
            }
        }
    }
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": scene_channel}]});
    ws.send(Message::Text(sub.to_string().into())).unwrap();
    let mut got = Vec::new();
    while got.len() < 5 {
        match ws.read().expect("scene updates keep coming") {
            Message::Binary(b) => {
                // opcode 1 (message data), subscription id, log time, payload
                assert_eq!(b[0], 1);
                assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                let scene = foxglove::messages::SceneUpdate::decode(&b[13..]).unwrap();
                assert_eq!(scene.entities[0].spheres.len(), 3);
                got.push(t);
            }
            _ => continue,
        }
    }
    assert!(got.windows(2).all(|w| w[1] > w[0]), "in simulated time order: {got:?}");
    drop(ws);
    signal_group(sim.0.id(), "INT");
    let status = wait_with_timeout(&mut sim.0, T);
    assert_eq!(status.code(), Some(130));
    let s = summary(&d.path().join("run"));
    assert!(s["recording"]["live_clients_max"].as_u64().unwrap() >= 1);
}

#[test]
fn a_run_stopped_with_ctrl_c_leaves_a_whole_recording() {
    let d = tempfile::tempdir().unwrap();
    let file = d.path().join("stopped.mcap");
    let f = file.display().to_string();
    let out = d.path().join("run").display().to_string();
    let p = paper_path();
    let mut sim = Sim(spawn_sim(
        &[
            "run",
            &p,
            "--robots",
            "3",
            "--ticks",
            "60000",
            "--controllers",
            "ipc",
            "--clock",
            "realtime",
            "--record",
            &f,
            "--out",
            &out,
        ],
        d.path(),
    ));
    // the robot processes up, then a couple of seconds of ticks at 100 Hz
    assert!(wait_until(Duration::from_secs(60), || file.exists()
        && children_of(sim.0.id()).len() >= 3));
    std::thread::sleep(Duration::from_millis(2500));
    signal_group(sim.0.id(), "INT");
    assert_eq!(wait_with_timeout(&mut sim.0, T).code(), Some(130));
    let rec = decode_all(&std::fs::read(&file).unwrap());
    assert!(rec.has_summary, "Ctrl-C stops after the tick: the file is finished");
    let s = summary(&d.path().join("run"));
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    assert!(ticks > 0, "{ticks}");
    let frames = s["recording"]["frames"].as_u64().unwrap() as usize;
    let dropped = s["recording"]["dropped_frames"].as_u64().unwrap() as usize;
    assert_eq!(frames + dropped, ticks);
    for topic in ["/scene", "/robots", "/swarm", "/latency"] {
        assert_eq!(rec.by_topic[topic].len(), frames, "{topic}");
    }
}

#[test]
fn a_killed_run_keeps_the_chunks_it_wrote() {
    let d = tempfile::tempdir().unwrap();
    let file = d.path().join("killed.mcap");
    let f = file.display().to_string();
    let out = d.path().join("run").display().to_string();
    let p = paper_path();
    // in process, ~2 MB of messages a second: the first chunk (1 MiB)
    // is written within a second
    let mut sim = Sim(spawn_sim(
        &[
            "run",
            &p,
            "--robots",
            "64",
            "--obstacles",
            "0",
            "--ticks",
            "100000000",
            "--controllers",
            "inproc",
            "--record",
            &f,
            "--out",
            &out,
        ],
        d.path(),
    ));
    assert!(
        wait_until(Duration::from_secs(60), || std::fs::metadata(&file)
            .is_ok_and(|m| m.len() > 400_000)),
        "a chunk reaches the disk"
    );
    signal(sim.0.id(), "KILL");
    let _ = wait_with_timeout(&mut sim.0, T);
    let bytes = std::fs::read(&file).unwrap();
    assert!(mcap::Summary::read(&bytes).is_err() || mcap::Summary::read(&bytes).unwrap().is_none());
    // the messages of every chunk on disk read back, in order, until the cut
    let mut scenes = 0;
    let mut last = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let Ok(m) = m else { break };
        if m.channel.topic == "/scene" {
            assert!(last.is_none_or(|t| m.log_time > t));
            last = Some(m.log_time);
            scenes += 1;
        }
    }
    assert!(scenes >= 10, "{scenes} scenes read back from the killed run's file");
}

fn run_traced(dir: &Path, extra: &[&str]) -> Vec<u8> {
    let p = paper_path();
    let mut args = vec!["run", &p, "--controllers", "inproc", "--robots", "4", "--ticks", "800"];
    args.extend_from_slice(extra);
    trace_of(&args, dir, T)
}

#[test]
fn world_json_replays_the_run_bit_for_bit() {
    let d = tempfile::tempdir().unwrap();
    let original = run_traced(&d.path().join("a"), &["--seed", "11"]);
    let world = d.path().join("a").join("world.json").display().to_string();
    // a scenario that would draw another world (other seed, 10 obstacles):
    // --world replaces it with the file's
    let replay = run_traced(&d.path().join("b"), &["--obstacles", "10", "--world", &world]);
    assert!(original == replay, "the replay's trace is the original's, bit for bit");
    let other = run_traced(&d.path().join("c"), &["--obstacles", "10"]);
    assert!(other != original);
    // the replayed world is the file's: move robot 0 and the trace moves
    let mut w: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&world).unwrap()).unwrap();
    assert_eq!(w["format"], "gyroswarm-world/1");
    assert_eq!(w["seed"], 11);
    assert_eq!(w["obstacles"].as_array().unwrap().len(), 150);
    let x = w["robots"][0]["position"][0].as_f64().unwrap();
    w["robots"][0]["position"][0] = serde_json::json!(x + 0.25);
    let moved = d.path().join("moved.json");
    std::fs::write(&moved, w.to_string()).unwrap();
    let m = moved.display().to_string();
    let shifted = run_traced(&d.path().join("d"), &["--world", &m]);
    let first_row = |t: &[u8]| String::from_utf8_lossy(t).lines().nth(1).unwrap().to_string();
    assert_ne!(first_row(&shifted), first_row(&original));
    assert!(first_row(&shifted).starts_with(&format!("0,0,{}", x + 0.25)));
    // a world of another size is refused, naming the file
    let o = sim_process(&["run", &paper_path(), "--robots", "5", "--world", &world], T);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("world.json") && err.contains("4 robots"), "{err}");
}

#[test]
fn montecarlo_writes_every_world_and_records_the_run_asked_for() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("mc");
    let o = out.display().to_string();
    let p = paper_path();
    let r = sim_process(
        &[
            "montecarlo",
            &p,
            "--runs",
            "3",
            "--ticks",
            "300",
            "--avoidance",
            "gyroscopic,apf",
            "--record-run",
            "2",
            "--out",
            &o,
        ],
        T,
    );
    assert_eq!(r.status.code(), Some(0), "{}", String::from_utf8_lossy(&r.stderr));
    let seed = paper().seed;
    for k in 0..3 {
        assert!(out.join("worlds").join(format!("seed-{}.json", seed + k)).exists());
    }
    // run 2 of apf, recorded, is run 2 of apf replayed from its world
    let rec = decode_all(&std::fs::read(out.join("record-run-2-apf.mcap")).unwrap());
    assert!(out.join("record-run-2-gyroscopic.mcap").exists());
    let world = out.join("worlds").join(format!("seed-{}.json", seed + 2));
    let w = world.display().to_string();
    let trace = trace_of(
        &[
            "run",
            &p,
            "--controllers",
            "inproc",
            "--ticks",
            "300",
            "--avoidance",
            "apf",
            "--world",
            &w,
        ],
        &d.path().join("replay"),
        T,
    );
    assert_same_bits(&positions(&rec), &trace_positions(&trace, 4));
    // a run that does not exist is refused before any work
    let r = sim_process(&["montecarlo", &p, "--runs", "3", "--record-run", "3", "--out", &o], T);
    assert_eq!(r.status.code(), Some(2));
}
