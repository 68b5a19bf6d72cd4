//! The fuzz targets and the property each checks: nothing panics, and whatever a reader
//! accepts is valid (unique trial ids, ≥ 1 step, finite values, shapes as declared).
use crate::mutate::{self, Rng};
use serde_json::Value;
use std::path::{Path, PathBuf};
use zlik::data::shard::{parse_shard, read_dir, ShardWriter, TrialData};

/// `Ok(true)`: accepted and valid; `Ok(false)`: refused with an error; `Err`: a
/// property violation (accepted but invalid).
pub type Verdict = Result<bool, String>;

pub trait Target {
    fn name(&self) -> &'static str;
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let mut b = input.to_vec();
        mutate::bytes(r, &mut b, other);
        b
    }
    fn check(&self, input: &[u8]) -> Verdict;
}

/// A scratch folder per process, for targets whose reader takes paths.
pub fn scratch() -> PathBuf {
    let base = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
    let d = base.join(format!("zlik-fuzz-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&d);
    d
}

fn valid_trials(trials: &[TrialData]) -> Result<(), String> {
    let mut ids = std::collections::HashSet::new();
    for t in trials {
        let id = &t.meta.trial_id;
        if !ids.insert(id.clone()) {
            return Err(format!("trial {id} accepted twice"));
        }
        let n = t.t.len();
        if n == 0 || t.poses.len() != n || t.cmds.len() != n {
            return Err(format!("trial {id}: {n} times, {} poses, {} cmds", t.poses.len(), t.cmds.len()));
        }
        let finite =
            t.t.iter().chain(t.poses.iter().flatten()).chain(t.cmds.iter().flatten()).all(|x| x.is_finite());
        if !finite || !t.meta.rate_hz.is_finite() || !t.meta.health.is_object() {
            return Err(format!("trial {id}: non-finite value or non-object health accepted"));
        }
    }
    Ok(())
}

fn shard_verdict(r: Result<Vec<TrialData>, zlik::data::shard::ShardProblem>) -> Verdict {
    match r {
        Ok(t) => valid_trials(&t).map(|_| true),
        Err(p) if p.file.as_os_str().is_empty() => Err(format!("a problem without its file: {p}")),
        Err(_) => Ok(false),
    }
}

/// Raw bytes of a shard (most flips die in zstd or the record framing).
pub struct ShardBytes;

impl Target for ShardBytes {
    fn name(&self) -> &'static str {
        "shard-bytes"
    }
    fn check(&self, input: &[u8]) -> Verdict {
        shard_verdict(parse_shard(Path::new("fuzz.mcap"), input, 20.0))
    }
}

/// Structure-aware: decode the messages, mutate their JSON and their order, re-encode
/// (zstd again), so the mutation reaches the record checks behind decompression.
pub struct ShardRecords;

fn messages(input: &[u8]) -> Vec<(bool, u64, Vec<u8>)> {
    let Ok(stream) = mcap::MessageStream::new(input) else { return vec![] };
    stream
        .map_while(Result::ok)
        .map(|m| (m.channel.topic == zlik::data::schema::TRIAL_TOPIC, m.log_time, m.data.to_vec()))
        .collect()
}

pub fn encode(msgs: &[(bool, u64, Vec<u8>)]) -> Vec<u8> {
    let path = scratch().join(format!("enc-{:?}.mcap", std::thread::current().id()));
    let write = || -> zlik::Result<()> {
        let mut w = ShardWriter::create(&path)?;
        for (trial, t, data) in msgs {
            w.write_json(*trial, *t, data)?;
        }
        w.finish()
    };
    let out = write().ok().and_then(|_| std::fs::read(&path).ok()).unwrap_or_default();
    let _ = std::fs::remove_file(&path);
    out
}

impl Target for ShardRecords {
    fn name(&self) -> &'static str {
        "shard-records"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let mut msgs = messages(input);
        if msgs.is_empty() {
            return ShardBytes.mutate(r, input, other);
        }
        for _ in 0..1 + r.below(3) {
            let i = r.below(msgs.len());
            match r.below(8) {
                0 => {
                    msgs.remove(i);
                    if msgs.is_empty() {
                        break;
                    }
                }
                1 => {
                    let m = msgs[i].clone();
                    msgs.insert(r.below(msgs.len() + 1), m);
                }
                2 => {
                    let j = r.below(msgs.len());
                    msgs.swap(i, j);
                }
                3 => msgs.extend(messages(other).into_iter().take(1 + r.below(30))),
                4 => mutate::bytes(r, &mut msgs[i].2, &[]),
                _ => {
                    if let Ok(mut v) = serde_json::from_slice::<Value>(&msgs[i].2) {
                        mutate::json(r, &mut v);
                        msgs[i].2 = v.to_string().into_bytes();
                    }
                }
            }
        }
        encode(&msgs)
    }
    fn check(&self, input: &[u8]) -> Verdict {
        ShardBytes.check(input)
    }
}

/// 2–3 shards in one folder (a container: u32 count, then u32 length + bytes each),
/// sometimes the same trial in two of them.
pub struct ShardDir;

pub fn pack(files: &[Vec<u8>]) -> Vec<u8> {
    let mut out = (files.len() as u32).to_le_bytes().to_vec();
    for f in files {
        out.extend((f.len() as u32).to_le_bytes());
        out.extend(f);
    }
    out
}

fn unpack(b: &[u8]) -> Vec<&[u8]> {
    let word = |at: usize| b.get(at..at + 4).map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]) as usize);
    let (Some(n), mut at, mut out) = (word(0), 4, vec![]) else { return vec![] };
    for _ in 0..n.min(3) {
        let Some(len) = word(at) else { break };
        let Some(f) = b.get(at + 4..(at + 4).saturating_add(len)) else { break };
        out.push(f);
        at += 4 + len;
    }
    out
}

impl Target for ShardDir {
    fn name(&self) -> &'static str {
        "shard-dir"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let mut files: Vec<Vec<u8>> = unpack(input).into_iter().map(<[u8]>::to_vec).collect();
        if files.is_empty() {
            files.push(other.to_vec());
        }
        match r.below(4) {
            0 if files.len() < 3 => files.push(files[r.below(files.len())].clone()),
            1 if files.len() < 3 => files.push(other.to_vec()),
            2 if files.len() > 1 => {
                files.remove(r.below(files.len()));
            }
            _ => {
                let i = r.below(files.len());
                files[i] = ShardRecords.mutate(r, &files[i], other);
            }
        }
        pack(&files)
    }
    fn check(&self, input: &[u8]) -> Verdict {
        let dir = scratch().join("dir");
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::create_dir_all(&dir);
        for (i, f) in unpack(input).iter().enumerate() {
            let _ = std::fs::write(dir.join(format!("shard-{i}.mcap")), f);
        }
        match read_dir(&dir, 20.0) {
            Ok((trials, _)) if trials.is_empty() => Ok(false), // every shard skipped
            Ok((trials, _)) => valid_trials(&trials).map(|_| true),
            Err(_) => Ok(false),
        }
    }
}
