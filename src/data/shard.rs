//! MCAP shards (docs/data.md, "Shards (MCAP)"): several whole trials per file, JSON messages with JSON
//! Schemas, zstd-compressed chunks. The reader checks every rule and reports a bad
//! file with the file, trial and field at fault; a bad file is skipped whole, never
//! half-read, and the rest of the dataset still loads.
use super::schema::*;
use mcap::records::MessageHeader;
use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// One trial as read back: metadata plus its steps as columns.
#[derive(Clone, Debug)]
pub struct TrialData {
    pub meta: Trial,
    pub t: Vec<f64>,
    pub poses: Vec<[f64; 6]>,
    pub cmds: Vec<[f64; 2]>,
    pub file: PathBuf,
}

/// What was wrong with a shard, located as precisely as the reader could.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{}: {}{}{}", file.display(), trial.as_ref().map(|t| format!("trial `{t}`: ")).unwrap_or_default(), field.as_ref().map(|f| format!("field `{f}`: ")).unwrap_or_default(), message)]
pub struct ShardProblem {
    pub file: PathBuf,
    pub trial: Option<String>,
    pub field: Option<String>,
    pub message: String,
}

pub struct ShardWriter {
    inner: mcap::Writer<BufWriter<std::fs::File>>,
    trial_channel: u16,
    step_channel: u16,
    /// Foxglove's 3D panel: `/tf` and `/zlik/pose` (`super::foxglove`).
    tf_channel: u16,
    pose_channel: u16,
    sequence: u32,
    /// The trial channel is schema version 2: trials may carry an onset record.
    onset: bool,
    /// Named in write errors.
    path: PathBuf,
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> crate::Error {
    crate::Error::data(path, format!("{e}"))
}

impl ShardWriter {
    pub fn create(path: &Path) -> crate::Result<Self> {
        Self::create_named(path, TRIAL_SCHEMA, STEP_SCHEMA, Some(mcap::Compression::Zstd))
    }

    /// A shard whose trials may carry an `onset` record (`zlik.Trial` version 2).
    pub fn create_onset(path: &Path) -> crate::Result<Self> {
        Self::create_versioned(path, TRIAL_SCHEMA, STEP_SCHEMA, Some(mcap::Compression::Zstd), true)
    }

    /// With other schema names or chunk compression: for tests of the reader's checks
    /// and the fuzz seeds (LZ4 and uncompressed chunks, as other MCAP tools write).
    pub fn create_named(
        path: &Path,
        trial_schema_name: &str,
        step_schema_name: &str,
        compression: Option<mcap::Compression>,
    ) -> crate::Result<Self> {
        Self::create_versioned(path, trial_schema_name, step_schema_name, compression, false)
    }

    fn create_versioned(
        path: &Path,
        trial_schema_name: &str,
        step_schema_name: &str,
        compression: Option<mcap::Compression>,
        onset: bool,
    ) -> crate::Result<Self> {
        let file = std::fs::File::create(path).map_err(crate::Error::io(path, "cannot create the shard"))?;
        let opts = mcap::WriteOptions::new()
            .compression(compression)
            .profile("")
            .library(concat!("zlik ", env!("CARGO_PKG_VERSION")));
        let mut inner = opts.create(BufWriter::new(file)).map_err(|e| io_err(path, e))?;
        let version = |v: &str| BTreeMap::from([("zlik.schema_version".to_string(), v.to_string())]);
        let (meta, trial_meta) =
            (version(SCHEMA_VERSION), version(if onset { ONSET_SCHEMA_VERSION } else { SCHEMA_VERSION }));
        let schema = if onset { onset_trial_schema() } else { trial_schema() };
        let ts = inner
            .add_schema(trial_schema_name, "jsonschema", schema.as_bytes())
            .map_err(|e| io_err(path, e))?;
        let ss = inner
            .add_schema(step_schema_name, "jsonschema", step_schema().as_bytes())
            .map_err(|e| io_err(path, e))?;
        let trial_channel =
            inner.add_channel(ts, TRIAL_TOPIC, "json", &trial_meta).map_err(|e| io_err(path, e))?;
        let step_channel = inner.add_channel(ss, STEP_TOPIC, "json", &meta).map_err(|e| io_err(path, e))?;
        let (tf_channel, pose_channel) = foxglove_channels(&mut inner).map_err(|e| io_err(path, e))?;
        Ok(Self {
            inner,
            trial_channel,
            step_channel,
            tf_channel,
            pose_channel,
            sequence: 0,
            onset,
            path: path.to_path_buf(),
        })
    }

    /// A raw JSON message on the trial (`trial = true`) or step topic, for converters
    /// that already hold JSON (and for tests that play a faulty producer).
    pub fn write_json(&mut self, trial: bool, log_time: u64, json: &[u8]) -> crate::Result<()> {
        let channel = if trial { self.trial_channel } else { self.step_channel };
        self.put(channel, log_time, json)
    }

    fn put(&mut self, channel: u16, log_time: u64, json: &[u8]) -> crate::Result<()> {
        self.sequence += 1;
        let header =
            MessageHeader { channel_id: channel, sequence: self.sequence, log_time, publish_time: log_time };
        self.inner
            .write_to_known_channel(&header, json)
            .map_err(|e| crate::Error::data(&self.path, format!("cannot write a message ({e})")))
    }

    /// Append one trial; `start_ns` is its start time (log_time = start + t).
    pub fn write_trial(&mut self, trial: &Trial, steps: &[Step], start_ns: u64) -> crate::Result<()> {
        let path = self.path.clone();
        if trial.onset.is_some() && !self.onset {
            return Err(crate::Error::data(
                &path,
                format!("trial {} has an onset: write it with ShardWriter::create_onset", trial.trial_id),
            ));
        }
        let enc = |v: Result<Vec<u8>, serde_json::Error>| {
            v.map_err(|e| crate::Error::data(&path, format!("trial {}: cannot encode ({e})", trial.trial_id)))
        };
        self.put(self.trial_channel, start_ns, &enc(serde_json::to_vec(trial))?)?;
        for s in steps {
            let ns = start_ns + (s.t * 1e9).round() as u64;
            self.put(self.step_channel, ns, &enc(serde_json::to_vec(s))?)?;
            self.put_pose(ns, &s.pose)?;
        }
        Ok(())
    }

    /// The Foxglove messages of one pose (`/tf`, `/zlik/pose`).
    pub fn put_pose(&mut self, ns: u64, pose: &[f64; 6]) -> crate::Result<()> {
        self.put(self.tf_channel, ns, &super::foxglove::tf_message(ns, pose))?;
        self.put(self.pose_channel, ns, &super::foxglove::pose_message(ns, pose))
    }

    pub fn finish(mut self) -> crate::Result<()> {
        let path = &self.path;
        self.inner
            .finish()
            .map_err(|e| crate::Error::data(path, format!("cannot finish the shard ({e})")))?;
        Ok(())
    }
}

/// Read and validate one shard. `rate_hz` is the rate the consumer is configured for.
/// The `/tf` and `/zlik/pose` channels (and their schemas) in `w`.
pub fn foxglove_channels<W: std::io::Write + std::io::Seek>(
    w: &mut mcap::Writer<W>,
) -> mcap::McapResult<(u16, u16)> {
    use super::foxglove::*;
    let none = BTreeMap::new();
    let ts = w.add_schema(TF_SCHEMA, "jsonschema", tf_schema().as_bytes())?;
    let ps = w.add_schema(POSE_SCHEMA, "jsonschema", pose_schema().as_bytes())?;
    Ok((w.add_channel(ts, TF_TOPIC, "json", &none)?, w.add_channel(ps, POSE_TOPIC, "json", &none)?))
}

pub fn read_shard(path: &Path, rate_hz: f64) -> Result<Vec<TrialData>, ShardProblem> {
    let bytes = std::fs::read(path).map_err(|e| ShardProblem {
        file: path.to_path_buf(),
        trial: None,
        field: None,
        message: format!("cannot read: {e}"),
    })?;
    parse_shard(path, &bytes, rate_hz)
}

/// [`read_shard`] on bytes already in memory (`path` only names them in problems).
pub fn parse_shard(path: &Path, bytes: &[u8], rate_hz: f64) -> Result<Vec<TrialData>, ShardProblem> {
    let problem = |trial: Option<&str>, field: Option<&str>, message: String| ShardProblem {
        file: path.to_path_buf(),
        trial: trial.map(str::to_string),
        field: field.map(str::to_string),
        message,
    };
    // Chunk CRCs are checked (zstd frames carry no checksum of their own, so a flipped
    // bit could silently change a pose value), and every length field before it is used.
    let stream = super::mcap_guard::messages(bytes).map_err(|e| {
        problem(None, None, format!("corrupt or truncated MCAP ({e}); the whole file is skipped"))
    })?;
    let mut trials: Vec<TrialData> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut other_topics: std::collections::BTreeSet<String> = Default::default();
    let mut ros2 = false; // CDR messages: a rosbag2 recording
    for msg in stream {
        let topic = msg.channel.topic.as_str();
        if topic != TRIAL_TOPIC && topic != STEP_TOPIC {
            ros2 |= msg.channel.message_encoding == "cdr";
            other_topics.insert(topic.to_string());
            continue; // other topics (camera, diagnostics) may share the file
        }
        let want = if topic == TRIAL_TOPIC { TRIAL_SCHEMA } else { STEP_SCHEMA };
        let schema = msg.channel.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("<none>");
        if schema != want {
            return Err(problem(
                None,
                None,
                format!("topic {topic} has schema `{schema}`, expected `{want}`"),
            ));
        }
        if let Some(v) = msg.channel.metadata.get("zlik.schema_version") {
            let known: &[&str] =
                if topic == TRIAL_TOPIC { &TRIAL_SCHEMA_VERSIONS } else { &[SCHEMA_VERSION] };
            if !known.contains(&v.as_str()) {
                return Err(problem(
                    None,
                    None,
                    format!(
                        "unknown {want} schema version {v} (this reader knows {}); upgrade zlik",
                        known.join(", ")
                    ),
                ));
            }
        }
        if msg.channel.message_encoding != "json" {
            return Err(problem(
                None,
                None,
                format!(
                    "topic {topic}: message encoding `{}`, expected `json`",
                    msg.channel.message_encoding
                ),
            ));
        }
        if topic == TRIAL_TOPIC {
            let trial: Trial = serde_json::from_slice(&msg.data).map_err(|e| {
                problem(trial_id_of(&msg.data).as_deref(), None, format!("bad {TRIAL_SCHEMA} message: {e}"))
            })?;
            if (trial.rate_hz - rate_hz).abs() > 1e-9 {
                return Err(problem(
                    Some(&trial.trial_id),
                    Some("rate_hz"),
                    format!("rate {} Hz, but the pipeline is configured for {rate_hz} Hz", trial.rate_hz),
                ));
            }
            if !trial.health.is_object() {
                return Err(problem(
                    Some(&trial.trial_id),
                    Some("health"),
                    format!("must be a JSON object (the structured health state), got {}", trial.health),
                ));
            }
            if index.contains_key(&trial.trial_id) {
                return Err(problem(Some(&trial.trial_id), Some("trial_id"), "trial appears twice".into()));
            }
            index.insert(trial.trial_id.clone(), trials.len());
            trials.push(TrialData {
                meta: trial,
                t: vec![],
                poses: vec![],
                cmds: vec![],
                file: path.to_path_buf(),
            });
            continue;
        }
        let step: Step = serde_json::from_slice(&msg.data).map_err(|e| {
            let (field, why) = diagnose_step(&msg.data).unwrap_or((None, e.to_string()));
            problem(trial_id_of(&msg.data).as_deref(), field, format!("bad {STEP_SCHEMA} message: {why}"))
        })?;
        let tid = step.trial_id.clone();
        let Some(&i) = index.get(&tid) else {
            return Err(problem(
                Some(&tid),
                Some("trial_id"),
                "step before (or without) its /zlik/trial message".into(),
            ));
        };
        if let Some((field, at)) = step.non_finite() {
            return Err(problem(
                Some(&tid),
                Some(field),
                format!("non-finite value at index {at}, step {}", step.step),
            ));
        }
        let td = &mut trials[i];
        let expected = td.t.len() as u64;
        if step.step != expected {
            return Err(problem(
                Some(&tid),
                Some("step"),
                format!(
                    "non-monotonic steps: got {} after {} steps (steps count 0, 1, 2, … with no gaps)",
                    step.step, expected
                ),
            ));
        }
        let t_expected = step.step as f64 / rate_hz;
        if let Some(&t0) = td.t.first() {
            if (step.t - t0 - t_expected).abs() > 0.25 / rate_hz {
                return Err(problem(
                    Some(&tid),
                    Some("t"),
                    format!(
                        "step {} at t = {:.4} s, expected {:.4} s at {rate_hz} Hz",
                        step.step,
                        step.t,
                        t0 + t_expected
                    ),
                ));
            }
        }
        td.t.push(step.t);
        td.poses.push(step.pose);
        td.cmds.push(step.cmd);
    }
    if trials.is_empty() {
        let topics: Vec<&str> = other_topics.iter().map(String::as_str).collect();
        let has = if topics.is_empty() {
            "no messages".to_string()
        } else {
            format!("topics {}", topics.join(", "))
        };
        let fix = if ros2 {
            format!(
                "it is a ROS 2 bag (CDR messages): convert it with `zlik data import-ros2 {} --out DIR` \
                 (--odom and --cmd pick the topics)",
                path.display()
            )
        } else {
            "a recording of another kind must be converted to ZLIK shards first".to_string()
        };
        return Err(problem(None, None, format!("no {TRIAL_TOPIC} messages (the file has {has}); {fix}")));
    }
    if let Some(t) = trials.iter().find(|t| t.t.is_empty()) {
        return Err(problem(
            Some(&t.meta.trial_id),
            Some("step"),
            format!("trial has no {STEP_TOPIC} messages"),
        ));
    }
    // Only now is a trial's length known: an onset must fall inside it.
    for t in &trials {
        if let Some((field, why)) = t.meta.onset.as_ref().and_then(|o| o.problem(t.t.len() as f64 / rate_hz))
        {
            return Err(problem(Some(&t.meta.trial_id), Some(field), why));
        }
    }
    Ok(trials)
}

/// Which field of a step message is at fault, when serde's message does not say.
fn diagnose_step(data: &[u8]) -> Option<(Option<&'static str>, String)> {
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(data) else {
        let text = String::from_utf8_lossy(data);
        return Some(match non_json_number(&text) {
            Some((field, token)) => {
                (Some(field), format!("`{token}` is not a JSON number (NaN/Infinity are not valid JSON)"))
            }
            None => (None, "not valid JSON".into()),
        });
    };
    let numbers = |x: &serde_json::Value, n: usize| {
        x.as_array().is_some_and(|a| a.len() == n && a.iter().all(|e| e.as_f64().is_some_and(f64::is_finite)))
    };
    for (field, n) in [("pose", 6), ("cmd", 2)] {
        match v.get(field) {
            None => return Some((Some(field), "missing".into())),
            Some(x) if !numbers(x, n) => {
                return Some((Some(field), format!("must be {n} finite numbers, got {x}")));
            }
            _ => {}
        }
    }
    for field in ["trial_id", "step", "t"] {
        if v.get(field).is_none() {
            return Some((Some(field), "missing".into()));
        }
    }
    None
}

/// The step field holding a `NaN`/`Infinity` token (which producers such as Python's
/// `json.dumps` write) in text that is therefore not JSON: the last key before it.
fn non_json_number(text: &str) -> Option<(&'static str, &'static str)> {
    let at = ["NaN", "-Infinity", "Infinity"].iter().filter_map(|t| text.find(t).map(|i| (i, *t))).min()?;
    let before = &text[..at.0];
    ["pose", "cmd", "t", "twist", "actuation", "step"]
        .into_iter()
        .filter_map(|f| before.rfind(&format!("\"{f}\"")).map(|i| (i, f)))
        .max()
        .map(|(_, f)| (f, at.1))
}

/// Best-effort trial id of a message that failed to parse, to name it in the error; read
/// from the text itself when the message is not valid JSON.
fn trial_id_of(data: &[u8]) -> Option<String> {
    if let Ok(v) = serde_json::from_slice::<serde_json::Value>(data) {
        return v.get("trial_id")?.as_str().map(str::to_string);
    }
    let text = String::from_utf8_lossy(data);
    let rest = text.split_once("\"trial_id\"")?.1.trim_start().strip_prefix(':')?.trim_start();
    let id = rest.strip_prefix('"')?.split('"').next()?;
    Some(id.to_string())
}

/// Every `.mcap` under `dir` (sorted), read and validated. Problems are returned beside
/// the trials that loaded; an empty or missing directory is an error.
pub fn read_dir(dir: &Path, rate_hz: f64) -> crate::Result<(Vec<TrialData>, Vec<ShardProblem>)> {
    let entries = std::fs::read_dir(dir).map_err(|e| {
        crate::Error::data(
            dir,
            format!("cannot list the dataset folder ({e}); generate one with `zlik generate`"),
        )
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(crate::Error::data(
            dir,
            format!(
                "no .mcap files in this dataset folder; generate one with `zlik generate --out {}`",
                dir.display()
            ),
        ));
    }
    let mut trials: Vec<TrialData> = Vec::new();
    let mut problems = Vec::new();
    // A trial in two files would make two "different" trials that a split by trial can
    // put on both sides of train/validation: the set is refused, not one copy skipped.
    let mut seen: HashMap<String, PathBuf> = HashMap::new();
    for f in files {
        match read_shard(&f, rate_hz) {
            Ok(t) => {
                for td in &t {
                    if let Some(first) = seen.insert(td.meta.trial_id.clone(), f.clone()) {
                        return Err(crate::Error::data(
                            dir,
                            format!(
                                "trial `{}` is in both {} and {}; remove the stale copy \
                             (regenerate with `zlik generate --force`)",
                                td.meta.trial_id,
                                first.display(),
                                f.display()
                            ),
                        ));
                    }
                }
                trials.extend(t)
            }
            Err(p) => problems.push(p),
        }
    }
    Ok((trials, problems))
}

#[cfg(test)]
#[path = "shard_tests.rs"]
mod tests;
